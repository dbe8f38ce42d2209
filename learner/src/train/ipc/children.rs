//! The actor processes a learner spawns: starting, reaping, stopping and describing them.
//!
//! The learner spawns copies of its own executable (`uavnes actor ...`), so the actors run
//! exactly the code (and the wire types) of the learner; a hand-started actor of another build
//! would be refused at join by the format version or the config fingerprint.

use std::fs::File;
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use uavnes_wire::RunId;

/// Why a process of a run could not be started or checked.
#[derive(Debug, thiserror::Error)]
pub enum SupervisorError {
    #[error("cannot start actor {id} ({exe})")]
    Spawn {
        id: u32,
        exe: String,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot create the actor log {path}")]
    Log {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// How to start an actor process of this run.
#[derive(Debug, Clone)]
pub struct Spawner {
    pub exe: PathBuf,
    pub run: RunId,
    /// The run's `config.toml` (the learner's effective config: equal fingerprints).
    pub config_path: PathBuf,
    pub seed: u64,
    /// Where `actor-<id>.log` (the child's stdout and stderr) goes.
    pub log_dir: PathBuf,
}

/// One spawned actor process.
#[derive(Debug)]
pub struct ChildActor {
    pub id: u32,
    /// Earlier processes of this id; the learner's Accept hands it to the actor.
    pub generation: u32,
    pub child: Child,
    pub started: Instant,
    /// When it was asked to stop (then SIGTERM, then SIGKILL if it does not go).
    pub stop_requested: Option<Instant>,
    pub terminated: bool,
    pub log: PathBuf,
}

impl ChildActor {
    pub fn pid(&self) -> u32 {
        self.child.id()
    }
}

/// An exited child.
#[derive(Debug)]
pub struct Reaped {
    pub id: u32,
    pub pid: u32,
    pub status: ExitStatus,
    pub stop_requested: bool,
    pub log: PathBuf,
}

/// The actor processes this learner started.
#[derive(Debug)]
pub struct Children {
    spawner: Spawner,
    pub live: Vec<ChildActor>,
}

impl Children {
    pub fn new(spawner: Spawner) -> Children {
        Children {
            spawner,
            live: Vec::new(),
        }
    }

    pub fn spawner(&self) -> &Spawner {
        &self.spawner
    }

    /// Starts `uavnes actor --run RUN --id ID --config RUN_DIR/config.toml --seed S`, output
    /// into `actor-<id>.log` (appended: a restarted id keeps its history). `generation` counts
    /// the earlier processes of this id (their random streams must not repeat); the learner's
    /// Accept tells it to the actor.
    pub fn spawn(&mut self, id: u32, generation: u32) -> Result<u32, SupervisorError> {
        let s = &self.spawner;
        let log = s.log_dir.join(format!("actor-{id}.log"));
        let out = File::options()
            .create(true)
            .append(true)
            .open(&log)
            .map_err(|source| SupervisorError::Log {
                path: log.clone(),
                source,
            })?;
        let err = out.try_clone().map_err(|source| SupervisorError::Log {
            path: log.clone(),
            source,
        })?;
        let child = Command::new(&s.exe)
            .arg("actor")
            .arg("--run")
            .arg(s.run.as_str())
            .arg("--id")
            .arg(id.to_string())
            .arg("--config")
            .arg(&s.config_path)
            .arg("--seed")
            .arg(s.seed.to_string())
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .spawn()
            .map_err(|source| SupervisorError::Spawn {
                id,
                exe: s.exe.display().to_string(),
                source,
            })?;
        let pid = child.id();
        self.live.push(ChildActor {
            id,
            generation,
            child,
            started: Instant::now(),
            stop_requested: None,
            terminated: false,
            log,
        });
        Ok(pid)
    }

    pub fn by_id(&self, id: u32) -> Option<&ChildActor> {
        self.live.iter().find(|c| c.id == id)
    }

    pub fn by_id_mut(&mut self, id: u32) -> Option<&mut ChildActor> {
        self.live.iter_mut().find(|c| c.id == id)
    }

    /// Collects every child that exited (non-blocking).
    pub fn reap(&mut self) -> Vec<Reaped> {
        let mut out = Vec::new();
        self.live.retain_mut(|c| match c.child.try_wait() {
            Ok(Some(status)) => {
                out.push(Reaped {
                    id: c.id,
                    pid: c.child.id(),
                    status,
                    stop_requested: c.stop_requested.is_some(),
                    log: c.log.clone(),
                });
                false
            }
            Ok(None) => true,
            Err(_) => true,
        });
        out
    }

    /// Escalates stops that take too long: SIGTERM after `grace`, SIGKILL after 2 x `grace`.
    pub fn enforce_stops(&mut self, grace: Duration) {
        for c in &mut self.live {
            let Some(t) = c.stop_requested else { continue };
            let waited = t.elapsed();
            if waited >= 2 * grace {
                let _ = c.child.kill();
            } else if waited >= grace && !c.terminated {
                c.terminated = true;
                signal(c.child.id(), libc::SIGTERM);
            }
        }
    }

    /// Stops every child: marks them as asked to stop (the caller has sent `Shutdown`), waits
    /// up to `grace` for them to exit, then SIGTERM, then SIGKILL; reaps them all.
    pub fn stop_all(&mut self, grace: Duration) -> Vec<Reaped> {
        let now = Instant::now();
        for c in &mut self.live {
            c.stop_requested.get_or_insert(now);
        }
        let mut out = Vec::new();
        let start = Instant::now();
        while !self.live.is_empty() {
            out.extend(self.reap());
            if self.live.is_empty() {
                break;
            }
            self.enforce_stops(grace);
            if start.elapsed() > 3 * grace {
                for c in &mut self.live {
                    let _ = c.child.kill();
                    let _ = c.child.wait();
                }
                out.extend(self.reap());
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        out
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        // Never leave orphans behind: a learner that fails mid-run still stops its actors.
        if !self.live.is_empty() {
            for c in &mut self.live {
                signal(c.child.id(), libc::SIGTERM);
            }
            let _ = self.stop_all(Duration::from_millis(500));
        }
    }
}

/// Sends `sig` to `pid` (ignores a process that is already gone).
pub fn signal(pid: u32, sig: libc::c_int) {
    if let Ok(p) = libc::pid_t::try_from(pid) {
        // SAFETY: kill(2) has no memory-safety preconditions.
        unsafe {
            libc::kill(p, sig);
        }
    }
}

/// "exit code 3", "killed by signal 9 (SIGKILL)".
pub fn describe_status(status: &ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    if let Some(code) = status.code() {
        format!("exit code {code}")
    } else if let Some(sig) = status.signal() {
        let name = match sig {
            libc::SIGKILL => " (SIGKILL)",
            libc::SIGTERM => " (SIGTERM)",
            libc::SIGINT => " (SIGINT)",
            libc::SIGSEGV => " (SIGSEGV)",
            libc::SIGABRT => " (SIGABRT)",
            libc::SIGBUS => " (SIGBUS)",
            _ => "",
        };
        format!("killed by signal {sig}{name}")
    } else {
        format!("{status}")
    }
}
