//! End-to-end tests of multi-process training over iceoryx2 with real processes of the real
//! binary (`uavnes-e2e`, the `uavnes` CLI built in this package): the learner spawns its actors
//! as copies of itself, exactly as `uavnes train --actors N` does for a user.
//!
//! Every test uses its own run id and run directory, so tests run in parallel without seeing
//! each other, and each checks that no file of its run is left in /dev/shm or /tmp/iceoryx2.
//! The scenario is tiny (40 users, 30-step episodes, small networks) so a run takes seconds on
//! the 2-core machine; long trainings are ended with SIGINT once the test has seen what it needs.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

const EXE: &str = env!("CARGO_BIN_EXE_uavnes-e2e");

/// The tiny scenario every test trains.
const TINY: &[&str] = &[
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

/// Episodes of a training the test ends itself (SIGINT): far more than it will reach.
const LONG: &str = "1000000";

// ---------------------------------------------------------------------------------------------

/// A child process whose stdout and stderr lines are collected as they come.
struct Proc {
    child: Child,
    out: Arc<Mutex<Vec<String>>>,
    err: Arc<Mutex<Vec<String>>>,
    status: Option<ExitStatus>,
}

fn collect(r: impl std::io::Read + Send + 'static) -> Arc<Mutex<Vec<String>>> {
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
    fn spawn(args: &[&str]) -> Proc {
        let mut child = Command::new(EXE)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start uavnes-e2e");
        let out = collect(child.stdout.take().unwrap());
        let err = collect(child.stderr.take().unwrap());
        Proc {
            child,
            out,
            err,
            status: None,
        }
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    fn stdout(&self) -> Vec<String> {
        self.out.lock().unwrap().clone()
    }

    fn stderr(&self) -> Vec<String> {
        self.err.lock().unwrap().clone()
    }

    fn transcript(&self) -> String {
        format!(
            "--- stdout\n{}\n--- stderr\n{}",
            self.stdout().join("\n"),
            self.stderr().join("\n")
        )
    }

    /// The first stdout line (from the start) that satisfies `pred`, waiting up to `timeout`.
    fn wait_line(&self, timeout: Duration, pred: impl Fn(&str) -> bool) -> Option<String> {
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
    fn wait_lines(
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

    fn wait_exit(&mut self, timeout: Duration) -> Option<ExitStatus> {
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

    fn signal(&self, sig: libc::c_int) {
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

fn signal(pid: u32, sig: libc::c_int) {
    // SAFETY: kill(2) has no memory-safety preconditions.
    unsafe {
        libc::kill(pid as libc::pid_t, sig);
    }
}

/// A process is gone when /proc has no entry, or only a zombie (exited, not yet reaped by
/// whoever adopted it).
fn process_gone(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        Ok(s) => s
            .rsplit_once(')')
            .map(|(_, rest)| rest.trim_start().starts_with('Z'))
            .unwrap_or(false),
    }
}

fn wait_gone(pid: u32, timeout: Duration) -> Option<Duration> {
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
fn actor_of(line: &str) -> Option<(u32, u32)> {
    let rest = line.strip_prefix("actor ")?;
    let (id, rest) = rest.split_once(" (pid ")?;
    let pid: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
    Some((id.parse().ok()?, pid.parse().ok()?))
}

fn joined(l: &str) -> bool {
    l.starts_with("actor ") && l.contains(" joined;")
}

// ---------------------------------------------------------------------------------------------

/// One training run of a test: unique id and directory; on a failing test its processes are
/// killed (by `Proc`'s drop) and its files removed.
struct Run {
    id: String,
    dir: PathBuf,
}

impl Run {
    fn new(tag: &str) -> Run {
        static COUNTER: AtomicU32 = AtomicU32::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let t = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap()
            .subsec_micros();
        let id = format!("e{tag}{}-{n}-{t}", std::process::id());
        assert!(id.len() <= 32, "{id}");
        let dir = std::env::temp_dir().join(format!("uavnes-e2e-{id}"));
        let _ = std::fs::remove_dir_all(&dir);
        Run { id, dir }
    }

    fn config(&self) -> String {
        self.dir.join("config.toml").display().to_string()
    }

    fn train(&self, actors: u32, episodes: &str, extra: &[&str]) -> Proc {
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
        Proc::spawn(&args)
    }

    fn summary(&self) -> serde_json::Value {
        let path = self.dir.join("ipc_summary.json");
        let text =
            std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        serde_json::from_str(&text).unwrap()
    }

    fn inspect(&self) -> serde_json::Value {
        let mut p = Proc::spawn(&["inspect", "--run", &self.id, "--json"]);
        let st = p.wait_exit(Duration::from_secs(10)).expect("inspect exits");
        assert!(st.success(), "inspect failed:\n{}", p.transcript());
        serde_json::from_str(&p.stdout().join("\n")).expect("inspect --json prints JSON")
    }

    /// Every path under /dev/shm or /tmp/iceoryx2 whose name contains the run id (independent
    /// of the wire layer's own bookkeeping).
    fn files(&self) -> Vec<PathBuf> {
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
    fn assert_clean(&self, timeout: Duration) {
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
    fn interrupt(&self, learner: &mut Proc) {
        learner.signal(libc::SIGINT);
        let st = learner
            .wait_exit(Duration::from_secs(15))
            .unwrap_or_else(|| panic!("learner did not stop on SIGINT:\n{}", learner.transcript()));
        assert!(!st.success(), "an interrupted training reports failure");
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
            if let Ok(run) = uavnes_shared::wire::RunId::new(&self.id) {
                let _ = uavnes_shared::wire::remove_run_files(&run);
            }
        } else {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

fn u(v: &serde_json::Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("not a u64: {v}"))
}

fn sessions(s: &serde_json::Value) -> Vec<serde_json::Value> {
    s["ipc"]["actors"].as_array().cloned().unwrap_or_default()
}

/// Every row an actor delivered is either trained on (received) or taken off the wire after the
/// end; per-actor sequence numbers have no gaps.
fn assert_accounted(s: &serde_json::Value) {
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

// ---------------------------------------------------------------------------------------------

#[test]
fn two_actors_train_and_every_row_is_accounted_for() {
    let run = Run::new("acc");
    let mut learner = run.train(2, "300", &[]);
    let st = learner
        .wait_exit(Duration::from_secs(60))
        .expect("training ends");
    assert!(st.success(), "{}", learner.transcript());
    let s = run.summary();
    assert_accounted(&s);
    assert_eq!(
        u(&s["learner"]["rows_dropped"]),
        0,
        "block: nothing dropped"
    );
    assert_eq!(u(&s["learner"]["episodes"]), 300);
    let a = sessions(&s);
    assert_eq!(a.len(), 2, "{s:#}");
    for (id, session) in a.iter().enumerate() {
        assert_eq!(u(&session["id"]), id as u64);
        assert_eq!(session["spawned"], true);
        assert_eq!(session["end"], "left");
        assert!(u(&session["rows_received"]) > 0, "actor {id} contributed");
    }
    // One metrics row per episode, as in process.
    let metrics = std::fs::read_to_string(run.dir.join("metrics.csv")).unwrap();
    assert_eq!(metrics.lines().count(), 1 + 300);
    // Both actors' episodes reached the log.
    for id in ["0", "1"] {
        assert!(
            metrics
                .lines()
                .skip(1)
                .any(|l| l.split(',').nth(1) == Some(id)),
            "no episode of actor {id} in metrics.csv"
        );
    }
    run.assert_clean(Duration::from_secs(2));
}

#[test]
fn an_actor_started_by_hand_joins_and_contributes() {
    let run = Run::new("hand");
    let mut learner = run.train(1, LONG, &[]);
    learner
        .wait_line(Duration::from_secs(20), joined)
        .unwrap_or_else(|| panic!("actor 0 did not join:\n{}", learner.transcript()));
    // No --id: the learner assigns one.
    let cfg = run.config();
    let mut hand = Proc::spawn(&["actor", "--run", &run.id, "--config", &cfg]);
    let line = learner
        .wait_line(Duration::from_secs(20), |l| {
            joined(l) && l.contains("started by hand")
        })
        .unwrap_or_else(|| {
            panic!(
                "the hand-started actor did not join:\n{}",
                learner.transcript()
            )
        });
    let (id, pid) = actor_of(&line).unwrap();
    assert_eq!(pid, hand.pid());
    assert_eq!(id, 1, "the lowest free id");
    // It contributes rows at once (the learner's live stats).
    let start = Instant::now();
    loop {
        let v = run.inspect();
        let rows = v["actors"]
            .as_array()
            .unwrap()
            .iter()
            .find(|a| u(&a["id"]) == u64::from(id))
            .map(|a| u(&a["rows"]))
            .unwrap_or(0);
        if rows > 0 {
            assert_eq!(u(&v["actors_connected"]), 2, "{v:#}");
            break;
        }
        assert!(start.elapsed() < Duration::from_secs(10), "{v:#}");
    }
    run.interrupt(&mut learner);
    // The hand-started actor got the Shutdown and left by itself.
    let st = hand
        .wait_exit(Duration::from_secs(5))
        .unwrap_or_else(|| panic!("hand-started actor still running:\n{}", hand.transcript()));
    assert!(st.success(), "{}", hand.transcript());
    assert!(
        hand.stdout()
            .iter()
            .any(|l| l.contains("the learner ended the run")),
        "{}",
        hand.transcript()
    );
    let s = run.summary();
    assert_accounted(&s);
    let mine = sessions(&s)
        .into_iter()
        .find(|a| u(&a["pid"]) == u64::from(pid))
        .expect("a session of the hand-started actor");
    assert_eq!(mine["spawned"], false);
    assert!(u(&mine["rows_received"]) > 0);
    run.assert_clean(Duration::from_secs(3));
}

#[test]
fn a_killed_actor_is_noticed_and_training_goes_on() {
    let run = Run::new("kill");
    let mut learner = run.train(2, LONG, &[]);
    let lines = learner
        .wait_lines(2, Duration::from_secs(20), joined)
        .unwrap_or_else(|| panic!("actors did not join:\n{}", learner.transcript()));
    let (victim, victim_pid) = lines.iter().filter_map(|l| actor_of(l)).max().unwrap();
    signal(victim_pid, libc::SIGKILL);
    let noticed = learner
        .wait_line(Duration::from_secs(5), |l| {
            actor_of(l) == Some((victim, victim_pid)) && l.contains("killed by signal 9")
        })
        .unwrap_or_else(|| panic!("the kill was not noticed:\n{}", learner.transcript()));
    assert!(noticed.contains("1 actor(s) left"), "{noticed}");
    // Training goes on with the other actor: its rows and the learner's updates grow.
    let a = run.inspect();
    thread::sleep(Duration::from_millis(1500));
    let b = run.inspect();
    assert_eq!(u(&b["actors_connected"]), 1, "{b:#}");
    assert!(u(&b["updates"]) > u(&a["updates"]), "{a:#}\n{b:#}");
    assert!(
        u(&b["rows_received"]) > u(&a["rows_received"]),
        "{a:#}\n{b:#}"
    );
    run.interrupt(&mut learner);
    let s = run.summary();
    let killed = sessions(&s)
        .into_iter()
        .find(|a| u(&a["pid"]) == u64::from(victim_pid))
        .expect("a session of the killed actor");
    assert_eq!(killed["end"], "killed", "{killed:#}");
    let survivor = sessions(&s)
        .into_iter()
        .find(|a| u(&a["pid"]) != u64::from(victim_pid))
        .unwrap();
    assert_eq!(survivor["rows_accounted"], true, "{survivor:#}");
    run.assert_clean(Duration::from_secs(3));
}

#[test]
fn actors_of_a_killed_learner_exit_by_themselves() {
    let run = Run::new("klrn");
    let mut learner = run.train(2, LONG, &[]);
    let lines = learner
        .wait_lines(2, Duration::from_secs(20), joined)
        .unwrap_or_else(|| panic!("actors did not join:\n{}", learner.transcript()));
    let pids: Vec<u32> = lines
        .iter()
        .filter_map(|l| actor_of(l))
        .map(|a| a.1)
        .collect();
    thread::sleep(Duration::from_millis(300)); // mid-stream
    learner.signal(libc::SIGKILL);
    learner.wait_exit(Duration::from_secs(5)).unwrap();
    for pid in pids {
        let took = wait_gone(pid, Duration::from_secs(5))
            .unwrap_or_else(|| panic!("actor pid {pid} still running 5 s after the learner died"));
        eprintln!(
            "actor pid {pid} exited {:.0} ms after the learner's SIGKILL",
            took.as_secs_f64() * 1e3
        );
    }
    for id in 0..2 {
        let log = std::fs::read_to_string(run.dir.join(format!("actor-{id}.log"))).unwrap();
        assert!(log.contains("the learner is gone"), "actor {id}: {log}");
    }
    // The last actor out removed the run's files, the dead learner's included.
    run.assert_clean(Duration::from_secs(3));
}

#[test]
fn two_runs_at_once_do_not_interfere() {
    let a = Run::new("two");
    let b = Run::new("two");
    // One blocks actors, one drops rows: both account for every row.
    let mut la = a.train(2, "200", &[]);
    let mut lb = b.train(2, "200", &["--set", "rate_limiter.on_full=\"drop\""]);
    for (run, l) in [(&a, &mut la), (&b, &mut lb)] {
        let st = l.wait_exit(Duration::from_secs(90)).expect("training ends");
        assert!(st.success(), "{}: {}", run.id, l.transcript());
    }
    for (run, l) in [(&a, &la), (&b, &lb)] {
        let s = run.summary();
        assert_accounted(&s);
        let mine: Vec<u64> = l
            .stdout()
            .iter()
            .filter(|l| joined(l))
            .filter_map(|l| actor_of(l))
            .map(|a| u64::from(a.1))
            .collect();
        let seen: Vec<u64> = sessions(&s).iter().map(|a| u(&a["pid"])).collect();
        assert_eq!(seen.len(), 2, "{s:#}");
        for pid in &seen {
            assert!(
                mine.contains(pid),
                "run {} saw another run's actor {pid}",
                run.id
            );
        }
    }
    assert_eq!(u(&a.summary()["learner"]["rows_dropped"]), 0);
    a.assert_clean(Duration::from_secs(2));
    b.assert_clean(Duration::from_secs(2));
}

#[test]
fn an_actor_with_another_config_is_refused() {
    let run = Run::new("fp");
    let mut learner = run.train(1, LONG, &[]);
    learner
        .wait_line(Duration::from_secs(20), joined)
        .unwrap_or_else(|| panic!("actor 0 did not join:\n{}", learner.transcript()));
    let cfg = run.config();
    let other = ["--config", cfg.as_str(), "--set", "users.count=41"];
    let mut show = Proc::spawn(&[&["config", "show"][..], &other[..]].concat());
    assert!(show.wait_exit(Duration::from_secs(10)).unwrap().success());
    let theirs = show.stdout()[0]
        .strip_prefix("# fingerprint = ")
        .unwrap()
        .to_string();
    let ours = learner
        .wait_line(Duration::from_secs(1), |l| l.starts_with("run id "))
        .unwrap();
    let ours = ours.split("config ").nth(1).unwrap()[..16].to_string();
    assert_ne!(ours, theirs);

    let mut actor = Proc::spawn(&[&["actor", "--run", run.id.as_str()][..], &other[..]].concat());
    let st = actor
        .wait_exit(Duration::from_secs(15))
        .unwrap_or_else(|| panic!("refused actor did not exit:\n{}", actor.transcript()));
    assert!(!st.success());
    let err: Vec<String> = actor
        .stderr()
        .into_iter()
        .filter(|l| !l.trim().is_empty())
        .collect();
    assert_eq!(err.len(), 1, "one line: {err:#?}");
    assert!(err[0].contains("fingerprint"), "{}", err[0]);
    assert!(
        err[0].contains(&ours) && err[0].contains(&theirs),
        "{}",
        err[0]
    );
    assert!(
        learner
            .wait_line(Duration::from_secs(2), |l| l.contains("refused an actor"))
            .is_some(),
        "{}",
        learner.transcript()
    );
    run.interrupt(&mut learner);
    run.assert_clean(Duration::from_secs(3));
}

#[test]
fn scale_spawns_and_stops_actors() {
    let run = Run::new("scale");
    let mut learner = run.train(1, LONG, &[]);
    learner
        .wait_line(Duration::from_secs(20), joined)
        .unwrap_or_else(|| panic!("actor 0 did not join:\n{}", learner.transcript()));
    let mut up = Proc::spawn(&["scale", "--run", &run.id, "--actors", "3"]);
    assert!(
        up.wait_exit(Duration::from_secs(10)).unwrap().success(),
        "{}",
        up.transcript()
    );
    learner
        .wait_lines(3, Duration::from_secs(20), joined)
        .unwrap_or_else(|| panic!("no 3 actors:\n{}", learner.transcript()));
    // The stats service is republished every 500 ms: wait for a snapshot that has the joins.
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut v = run.inspect();
    while u(&v["actors_connected"]) != 3 && Instant::now() < deadline {
        thread::sleep(Duration::from_millis(200));
        v = run.inspect();
    }
    assert_eq!(u(&v["actors_connected"]), 3, "{v:#}");
    let mut down = Proc::spawn(&["scale", "--run", &run.id, "--actors", "1"]);
    assert!(down.wait_exit(Duration::from_secs(10)).unwrap().success());
    learner
        .wait_lines(2, Duration::from_secs(10), |l| {
            l.starts_with("actor ") && l.ends_with(" left")
        })
        .unwrap_or_else(|| panic!("actors did not leave:\n{}", learner.transcript()));
    let v = run.inspect();
    assert_eq!(u(&v["actors_connected"]), 1, "{v:#}");
    run.interrupt(&mut learner);
    let s = run.summary();
    let stopped = sessions(&s)
        .iter()
        .filter(|a| a["end"] == "stopped")
        .count();
    assert_eq!(stopped, 2, "{s:#}");
    assert_accounted(&s);
    run.assert_clean(Duration::from_secs(3));
}

#[test]
fn commands_on_a_run_that_does_not_exist_fail_clearly() {
    let id = format!("enone{}", std::process::id());
    for (args, want) in [
        (
            vec!["inspect", "--run", id.as_str(), "--json"],
            "is not running",
        ),
        (vec!["actor", "--run", id.as_str()], "has no live learner"),
        (
            vec!["scale", "--run", id.as_str(), "--actors", "2"],
            "has no live learner",
        ),
        (vec!["inspect", "--run", "bad/id"], "invalid run id"),
    ] {
        let mut p = Proc::spawn(&args);
        let st = p.wait_exit(Duration::from_secs(10)).unwrap();
        assert!(!st.success(), "{args:?}");
        let err = p.stderr();
        assert_eq!(err.len(), 1, "{args:?}: {err:#?}");
        assert!(err[0].contains(want), "{args:?}: {}", err[0]);
    }
    let nothing = Run {
        id: id.clone(),
        dir: std::env::temp_dir().join(format!("uavnes-e2e-{id}")),
    };
    nothing.assert_clean(Duration::from_secs(1));
}
