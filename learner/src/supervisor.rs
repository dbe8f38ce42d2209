//! Processes of a multi-process run: spawning and reaping actor processes, the run id, the
//! shared-memory budget, and removing a run's files when its last process leaves.
//!
//! The learner spawns copies of its own executable (`uavnes actor ...`), so the actors run
//! exactly the code (and the wire types) of the learner; a hand-started actor of another build
//! would be refused at join by the format version or the config fingerprint.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use uavnes_shared::wire::{self, RunId, WireParams, qos};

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
    #[error(
        "not enough shared memory: {dir} has {free_mib:.0} MiB free, the run needs about {need_mib:.0} MiB \
         for {actors} actor(s) ({per_actor_mib:.1} MiB each); enlarge it (docker: --shm-size) or lower \
         ipc.batch_rows / ipc.subscriber_buffer / --actors"
    )]
    ShmTooSmall {
        dir: String,
        free_mib: f64,
        need_mib: f64,
        per_actor_mib: f64,
        actors: usize,
    },
    #[error("cannot read the free space of {dir}")]
    Statvfs {
        dir: String,
        #[source]
        source: std::io::Error,
    },
}

/// A fresh run id: `r<pid>-<seconds since 2020 in base 36><microseconds>`, at most 32 chars.
pub fn new_run_id() -> RunId {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    let secs = now.as_secs().saturating_sub(1_577_836_800); // 2020-01-01
    let id = format!(
        "r{}-{}{:06}",
        std::process::id(),
        base36(secs),
        now.subsec_micros()
    );
    RunId::new(&id).expect("a generated run id is valid")
}

fn base36(mut v: u64) -> String {
    const DIGITS: &[u8] = b"0123456789abcdefghijklmnopqrstuvwxyz";
    let mut out = Vec::new();
    loop {
        out.push(DIGITS[(v % 36) as usize]);
        v /= 36;
        if v == 0 {
            break;
        }
    }
    out.reverse();
    String::from_utf8(out).expect("ascii")
}

/// Shared memory the run's services map with `actors` actors, by the wire layer's estimates
/// (transitions dominate; control and stats are a few KiB).
pub fn shm_estimate(params: &WireParams, n_params: usize, actors: usize) -> u64 {
    (qos::transitions_shm_bytes(params) * actors + qos::weights_shm_bytes(params, n_params)) as u64
        + (1 << 20)
}

/// Free bytes of the file system at `dir` (for non-root users: `f_bavail`).
pub fn free_bytes(dir: &Path) -> Result<u64, SupervisorError> {
    use std::os::unix::ffi::OsStrExt;
    let err = |source| SupervisorError::Statvfs {
        dir: dir.display().to_string(),
        source,
    };
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes())
        .map_err(|_| err(std::io::Error::from(std::io::ErrorKind::InvalidInput)))?;
    // SAFETY: `c` is a valid C string, `st` a properly sized, writable statvfs.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::statvfs(c.as_ptr(), &mut st) };
    if rc != 0 {
        return Err(err(std::io::Error::last_os_error()));
    }
    Ok(st.f_bavail as u64 * st.f_frsize as u64)
}

/// Refuses to start when `/dev/shm` cannot hold the run: iceoryx2 would fail (or the kernel
/// SIGBUS the process) in the middle of the run instead.
pub fn check_shm_space(
    params: &WireParams,
    n_params: usize,
    actors: usize,
) -> Result<(), SupervisorError> {
    let dir = Path::new(wire::SHM_DIR);
    let free = free_bytes(dir)?;
    let need = shm_estimate(params, n_params, actors);
    if free < need {
        let mib = |b: u64| b as f64 / (1 << 20) as f64;
        return Err(SupervisorError::ShmTooSmall {
            dir: dir.display().to_string(),
            free_mib: mib(free),
            need_mib: mib(need),
            per_actor_mib: mib(qos::transitions_shm_bytes(params) as u64),
            actors,
        });
    }
    Ok(())
}

/// Whether a process of the run may still be alive.
pub fn run_is_live(run: &RunId) -> bool {
    wire::run_nodes(run)
        .map(|n| n.iter().any(|n| n.may_be_alive()))
        .unwrap_or(true)
}

/// Whether the run has a live learner node.
pub fn learner_alive(run: &RunId) -> Result<bool, wire::WireError> {
    let name = wire::NodeRole::Learner.node_name(run);
    Ok(wire::run_nodes(run)?
        .iter()
        .any(|n| n.state == "alive" && n.name.as_deref() == Some(name.as_str())))
}

/// The last process of a run removes the files iceoryx2 leaves (the node counter segment,
/// leftovers of dead nodes). Call after dropping this process's node. While other nodes are
/// alive it waits up to `wait` for them (they may be leaving at this moment), then leaves the
/// job to them. Returns whether the run's files are gone.
pub fn remove_run_files_if_last(run: &RunId, wait: Duration) -> bool {
    let start = Instant::now();
    loop {
        match wire::remove_run_files(run) {
            Ok(_) => return wire::run_files(run).map(|f| f.is_empty()).unwrap_or(false),
            Err(wire::WireError::RunInUse { .. }) if start.elapsed() < wait => {
                std::thread::sleep(Duration::from_millis(50));
            }
            Err(_) => return false,
        }
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids_are_valid_and_short() {
        let a = new_run_id();
        assert!(a.as_str().len() <= wire::MAX_RUN_ID_LEN, "{a}");
        assert!(a.as_str().starts_with('r'));
        assert_eq!(base36(0), "0");
        assert_eq!(base36(36 * 36 - 1), "zz");
        // Worst case: 10-digit pid, 8 base-36 digits, 6 of microseconds.
        let worst = format!(
            "r{}-{}{:06}",
            u32::MAX,
            base36(u64::from(u32::MAX) * 36),
            999_999
        );
        assert!(worst.len() <= wire::MAX_RUN_ID_LEN, "{worst}");
    }

    #[test]
    fn shm_free_space_is_readable() {
        assert!(free_bytes(Path::new("/dev/shm")).is_ok());
    }
}
