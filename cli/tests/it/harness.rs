//! The process-test harness the end-to-end tests share: children of the real binary with
//! their output collected as it comes, waits with deadlines (never bare sleeps), unique run ids
//! and run directories, and scans of the run's files in /dev/shm and /tmp/iceoryx2.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// The `uavnes` binary of this package.
pub fn exe() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_uavnes"))
}

/// The rogue publisher (`examples/rogue_publisher.rs`, which `cargo test` builds): a peer that
/// joins a training and sends it malformed batches. It sits in `examples/` next to the test's
/// `deps/` directory.
pub fn rogue_publisher() -> PathBuf {
    let me = std::env::current_exe().expect("the test's own path");
    let dir = me
        .parent()
        .and_then(|d| {
            if d.ends_with("deps") {
                d.parent()
            } else {
                Some(d)
            }
        })
        .expect("target directory");
    let exe = dir.join("examples").join("rogue_publisher");
    assert!(exe.exists(), "{} is not built", exe.display());
    exe
}

/// The tiny scenario every test trains.
pub const TINY: &[&str] = &[
    "--set",
    "users.count=40",
    "--set",
    "episode.steps=30",
    "--set",
    "maddpg.actor_hidden=[16]",
    "--set",
    "maddpg.critic_hidden=[32]",
    "--set",
    "maddpg.batch_size=32",
    "--set",
    "replay.capacity=4096",
    "--set",
    "rate_limiter.min_size_to_sample=256",
];

/// A fresh path under the temp dir, unique to this process, call and moment (not created).
pub fn unique_path(tag: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("uavnes-{tag}-{}", unique_suffix()));
    let _ = std::fs::remove_dir_all(&p);
    p
}

/// `<pid>-<call>-<µs>`: distinct across processes, calls and moments.
fn unique_suffix() -> String {
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let t = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .subsec_micros();
    format!("{}-{n}-{t}", std::process::id())
}

/// Episodes of a training the test ends itself (SIGINT): far more than it will reach.
pub const LONG: &str = "1000000";

// ---------------------------------------------------------------------------------------------

/// A child process whose stdout and stderr lines are collected as they come.
pub struct Proc {
    pub child: Child,
    out: Arc<Mutex<Vec<String>>>,
    err: Arc<Mutex<Vec<String>>>,
    status: Option<ExitStatus>,
}

pub fn collect(r: impl std::io::Read + Send + 'static) -> Arc<Mutex<Vec<String>>> {
    let lines = Arc::new(Mutex::new(Vec::new()));
    let l = lines.clone();
    thread::spawn(move || {
        for line in BufReader::new(r).lines().map_while(Result::ok) {
            l.lock().unwrap().push(line);
        }
    });
    lines
}

impl Proc {
    pub fn spawn(args: &[&str]) -> Proc {
        Proc::spawn_with(args, |_| {})
    }

    /// Like [`Proc::spawn`], after `setup` adjusted the command (environment, `pre_exec`).
    pub fn spawn_with(args: &[&str], setup: impl FnOnce(&mut Command)) -> Proc {
        Proc::spawn_exe(&exe(), args, setup)
    }

    /// Another executable than `uavnes` (the rogue publisher).
    pub fn spawn_exe(exe: &Path, args: &[&str], setup: impl FnOnce(&mut Command)) -> Proc {
        let mut cmd = Command::new(exe);
        cmd.args(args);
        setup(&mut cmd);
        let mut child = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start the process");
        let out = collect(child.stdout.take().unwrap());
        let err = collect(child.stderr.take().unwrap());
        Proc {
            child,
            out,
            err,
            status: None,
        }
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    pub fn stdout(&self) -> Vec<String> {
        self.out.lock().unwrap().clone()
    }

    pub fn stderr(&self) -> Vec<String> {
        self.err.lock().unwrap().clone()
    }

    pub fn transcript(&self) -> String {
        format!(
            "--- stdout\n{}\n--- stderr\n{}",
            self.stdout().join("\n"),
            self.stderr().join("\n")
        )
    }

    /// The first stdout line (from the start) that satisfies `pred`, waiting up to `timeout`.
    pub fn wait_line(&self, timeout: Duration, pred: impl Fn(&str) -> bool) -> Option<String> {
        let start = Instant::now();
        loop {
            if let Some(l) = self.stdout().iter().find(|l| pred(l)) {
                return Some(l.clone());
            }
            if start.elapsed() > timeout {
                return None;
            }
            thread::sleep(Duration::from_millis(20));
        }
    }

    /// Stdout lines satisfying `pred` once there are `n` of them.
    pub fn wait_lines(
        &self,
        n: usize,
        timeout: Duration,
        pred: impl Fn(&str) -> bool,
    ) -> Option<Vec<String>> {
        let start = Instant::now();
        loop {
            let got: Vec<String> = self.stdout().into_iter().filter(|l| pred(l)).collect();
            if got.len() >= n {
                return Some(got);
            }
            if start.elapsed() > timeout {
                return None;
            }
            thread::sleep(Duration::from_millis(20));
        }
    }

    pub fn wait_exit(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let start = Instant::now();
        loop {
            if let Some(s) = self.status {
                return Some(s);
            }
            if let Ok(Some(s)) = self.child.try_wait() {
                self.status = Some(s);
                // Let the reader threads take the last lines.
                thread::sleep(Duration::from_millis(50));
                return Some(s);
            }
            if start.elapsed() > timeout {
                return None;
            }
            thread::sleep(Duration::from_millis(20));
        }
    }

    pub fn signal(&self, sig: libc::c_int) {
        signal(self.pid(), sig);
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.status.is_none() && matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

pub fn signal(pid: u32, sig: libc::c_int) {
    // SAFETY: kill(2) has no memory-safety preconditions.
    unsafe {
        libc::kill(pid as libc::pid_t, sig);
    }
}

/// A process is gone when /proc has no entry, or only a zombie (exited, not yet reaped by
/// whoever adopted it).
pub fn process_gone(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        Ok(s) => s
            .rsplit_once(')')
            .map(|(_, rest)| rest.trim_start().starts_with('Z'))
            .unwrap_or(false),
    }
}

pub fn wait_gone(pid: u32, timeout: Duration) -> Option<Duration> {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if process_gone(pid) {
            return Some(start.elapsed());
        }
        thread::sleep(Duration::from_millis(20));
    }
    None
}

/// "actor 3 (pid 1234...": (id, pid).
pub fn actor_of(line: &str) -> Option<(u32, u32)> {
    let rest = line.strip_prefix("actor ")?;
    let (id, rest) = rest.split_once(" (pid ")?;
    let pid: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
    Some((id.parse().ok()?, pid.parse().ok()?))
}

pub fn joined(l: &str) -> bool {
    l.starts_with("actor ") && l.contains(" joined;")
}

// ---------------------------------------------------------------------------------------------

/// One training run of a test: unique id and directory; on a failing test its processes are
/// killed (by `Proc`'s drop) and its files removed.
pub struct Run {
    pub id: String,
    pub dir: PathBuf,
}

impl Run {
    pub fn new(tag: &str) -> Run {
        let id = format!("e{tag}{}", unique_suffix());
        assert!(id.len() <= 32, "{id}");
        let dir = std::env::temp_dir().join(format!("uavnes-e2e-{id}"));
        let _ = std::fs::remove_dir_all(&dir);
        Run { id, dir }
    }

    pub fn config(&self) -> String {
        self.dir.join("config.toml").display().to_string()
    }

    pub fn train(&self, actors: u32, episodes: &str, extra: &[&str]) -> Proc {
        self.train_with(actors, episodes, extra, |_| {})
    }

    /// `uavnes train` of this run, `setup` adjusting the command (see [`Proc::spawn_with`]).
    pub fn train_with(
        &self,
        actors: u32,
        episodes: &str,
        extra: &[&str],
        setup: impl FnOnce(&mut Command),
    ) -> Proc {
        let dir = self.dir.display().to_string();
        let actors = actors.to_string();
        let mut args = vec![
            "train",
            "--run",
            &self.id,
            "--out",
            &dir,
            "--actors",
            &actors,
            "--episodes",
            episodes,
            "--eval-episodes",
            "0",
        ];
        args.extend_from_slice(TINY);
        args.extend_from_slice(extra);
        Proc::spawn_with(&args, setup)
    }

    /// `uavnes train --resume RUN_DIR --run ID` (the run's own config; no --set allowed).
    /// `train --resume` of this run; without `episodes` it trains to the run's own target.
    pub fn resume(&self, actors: u32, episodes: Option<&str>, extra: &[&str]) -> Proc {
        let dir = self.dir.display().to_string();
        let actors = actors.to_string();
        let mut args = vec![
            "train",
            "--resume",
            &dir,
            "--run",
            &self.id,
            "--actors",
            &actors,
            "--eval-episodes",
            "0",
        ];
        if let Some(e) = episodes {
            args.extend(["--episodes", e]);
        }
        args.extend_from_slice(extra);
        Proc::spawn(&args)
    }

    /// The checkpoint's `state.json`, parsed.
    pub fn state(&self) -> serde_json::Value {
        let path = self.dir.join("checkpoint/state.json");
        let text =
            std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        serde_json::from_str(&text).unwrap()
    }

    pub fn summary(&self) -> serde_json::Value {
        let path = self.dir.join("ipc_summary.json");
        let text =
            std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        serde_json::from_str(&text).unwrap()
    }

    pub fn inspect(&self) -> serde_json::Value {
        let mut p = Proc::spawn(&["inspect", "--run", &self.id, "--json"]);
        let st = p.wait_exit(Duration::from_secs(10)).expect("inspect exits");
        assert!(st.success(), "inspect failed:\n{}", p.transcript());
        serde_json::from_str(&p.stdout().join("\n")).expect("inspect --json prints JSON")
    }

    /// Every path under /dev/shm or /tmp/iceoryx2 whose name contains the run id (independent
    /// of the wire layer's own bookkeeping).
    pub fn files(&self) -> Vec<PathBuf> {
        fn scan(dir: &Path, needle: &str, depth: usize, out: &mut Vec<PathBuf>) {
            let Ok(rd) = std::fs::read_dir(dir) else {
                return;
            };
            for e in rd.flatten() {
                if e.file_name().to_string_lossy().contains(needle) {
                    out.push(e.path());
                }
                if depth > 0 && e.file_type().map(|t| t.is_dir()).unwrap_or(false) {
                    scan(&e.path(), needle, depth - 1, out);
                }
            }
        }
        let needle = format!("uavnes.{}.", self.id);
        let mut out = Vec::new();
        scan(Path::new("/dev/shm"), &needle, 0, &mut out);
        scan(Path::new("/tmp/iceoryx2"), &needle, 4, &mut out);
        out
    }

    /// The run's files are gone (within `timeout`: the last process may still be leaving).
    pub fn assert_clean(&self, timeout: Duration) {
        let start = Instant::now();
        loop {
            let left = self.files();
            if left.is_empty() {
                return;
            }
            assert!(
                start.elapsed() < timeout,
                "files of run {} remain: {left:#?}",
                self.id
            );
            thread::sleep(Duration::from_millis(50));
        }
    }

    /// Ends a long training with SIGINT (as Ctrl-C does) and waits for the learner.
    pub fn interrupt(&self, learner: &mut Proc) {
        learner.signal(libc::SIGINT);
        let st = learner
            .wait_exit(Duration::from_secs(15))
            .unwrap_or_else(|| panic!("learner did not stop on SIGINT:\n{}", learner.transcript()));
        assert!(
            st.success(),
            "an interrupted training checkpoints and exits 0:\n{}",
            learner.transcript()
        );
        assert!(
            learner
                .stderr()
                .iter()
                .any(|l| l.contains("interrupted by SIGINT")),
            "{}",
            learner.transcript()
        );
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        if thread::panicking() {
            // The processes are killed by then (Procs are declared after the Run).
            thread::sleep(Duration::from_millis(100));
            if let Ok(run) = uavnes_wire::RunId::new(&self.id) {
                let _ = uavnes_wire::remove_run_files(&run);
            }
        } else {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

pub fn u(v: &serde_json::Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("not a u64: {v}"))
}

pub fn sessions(s: &serde_json::Value) -> Vec<serde_json::Value> {
    s["ipc"]["actors"].as_array().cloned().unwrap_or_default()
}

/// Every row an actor delivered is either trained on (received) or taken off the wire after the
/// end; per-actor sequence numbers have no gaps.
pub fn assert_accounted(s: &serde_json::Value) {
    let ipc = &s["ipc"];
    assert_eq!(ipc["all_rows_accounted"], true, "{s:#}");
    assert_eq!(
        u(&ipc["rows_sent_reported"]),
        u(&ipc["rows_received"]) + u(&ipc["rows_after_end"]),
        "{s:#}"
    );
    assert_eq!(u(&ipc["seq_gaps"]), 0, "{s:#}");
    assert_eq!(u(&ipc["batches_rejected"]), 0, "{s:#}");
    // The learner's own count (what it handed to the replay or dropped) is the wire's.
    assert_eq!(
        u(&s["learner"]["rows_received"]),
        u(&ipc["rows_received"]),
        "{s:#}"
    );
    for a in sessions(s) {
        assert_eq!(a["rows_accounted"], true, "{a:#}");
        assert_eq!(u(&a["seq_gaps"]), 0, "{a:#}");
        let r = &a["reported"];
        assert_eq!(
            u(&r["rows_delivered"]),
            u(&a["rows_received"]) + u(&a["rows_after_end"]),
            "{a:#}"
        );
        assert_eq!(u(&r["rows_undelivered"]), 0, "{a:#}");
    }
}
