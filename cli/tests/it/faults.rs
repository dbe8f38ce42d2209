//! Faults during training, with real processes of the real binary: a SIGKILLed actor is
//! respawned (up to `ipc.max_respawns`), a SIGKILLed learner is resumed from its checkpoint,
//! SIGINT / SIGTERM checkpoint and exit 0, a full disk while checkpointing keeps the previous
//! checkpoint, `uavnes clean` removes a dead run's files (and refuses a live run), and an
//! actor id already taken is refused. docs/reliability.md lists what each test guarantees.

use std::os::unix::process::CommandExt;
use std::path::Path;
use std::thread;
use std::time::{Duration, Instant};

use crate::harness::*;

/// Polls `f` every 20 ms until it gives a value, for at most `timeout`.
fn wait_for<T>(timeout: Duration, what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let start = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
        thread::sleep(Duration::from_millis(20));
    }
}

/// The episode counter of the run's checkpoint, once one exists.
fn checkpoint_episodes(run: &Run) -> Option<u64> {
    let text = std::fs::read_to_string(run.dir.join("checkpoint/state.json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    v["counters"]["episodes"].as_u64()
}

fn metrics_rows(run: &Run) -> usize {
    std::fs::read_to_string(run.dir.join("metrics.csv"))
        .map(|t| t.lines().count().saturating_sub(1))
        .unwrap_or(0)
}

/// `uavnes train --in-process` of this run (threads, no run id).
fn train_in_process(
    run: &Run,
    episodes: &str,
    extra: &[&str],
    setup: impl FnOnce(&mut std::process::Command),
) -> Proc {
    let dir = run.dir.display().to_string();
    let mut args = vec![
        "train",
        "--in-process",
        "--actors",
        "2",
        "--out",
        &dir,
        "--episodes",
        episodes,
        "--eval-episodes",
        "0",
    ];
    args.extend_from_slice(TINY);
    args.extend_from_slice(extra);
    Proc::spawn_with(&args, setup)
}

/// Resumes the run in process for `more` episodes beyond its checkpoint: the checkpoint loads
/// and training continues from its counters.
fn assert_resumes(run: &Run, more: u64) {
    let at = checkpoint_episodes(run).expect("a checkpoint");
    let dir = run.dir.display().to_string();
    let target = (at + more).to_string();
    let mut r = Proc::spawn(&[
        "train",
        "--resume",
        &dir,
        "--in-process",
        "--actors",
        "1",
        "--episodes",
        &target,
        "--eval-episodes",
        "0",
    ]);
    let st = r
        .wait_exit(Duration::from_secs(60))
        .unwrap_or_else(|| panic!("resume did not finish:\n{}", r.transcript()));
    assert!(st.success(), "resume failed:\n{}", r.transcript());
    let want = format!("resuming {dir} at episode {at},");
    assert!(
        r.stdout().iter().any(|l| l.starts_with(&want)),
        "{want}\n{}",
        r.transcript()
    );
    assert_eq!(checkpoint_episodes(run), Some(at + more));
}

fn seeds_in_log(path: &Path) -> Vec<(u32, u64)> {
    let log = std::fs::read_to_string(path).unwrap_or_default();
    log.lines()
        .filter_map(|l| {
            let rest = l.split(": generation ").nth(1)?;
            let (g, seed) = rest.split_once(", rollout seed ")?;
            Some((g.parse().ok()?, seed.trim().parse().ok()?))
        })
        .collect()
}

// ---------------------------------------------------------------------------------------------

/// Trains `run` with 2 actors and `ipc.max_respawns = respawns`, SIGKILLs the higher id's process
/// once both joined, and waits for the learner's line about it that contains all of `announced`.
/// Returns the learner, the id and the dead pid.
fn kill_the_second_actor(run: &Run, respawns: u32, announced: &[&str]) -> (Proc, u32, u32) {
    let respawns = format!("ipc.max_respawns={respawns}");
    let learner = run.train(2, LONG, &["--set", &respawns]);
    let lines = learner
        .wait_lines(2, Duration::from_secs(20), joined)
        .unwrap_or_else(|| panic!("actors did not join:\n{}", learner.transcript()));
    let (victim, pid) = lines.iter().filter_map(|l| actor_of(l)).max().unwrap();
    signal(pid, libc::SIGKILL);
    learner
        .wait_line(Duration::from_secs(5), |l| {
            actor_of(l) == Some((victim, pid)) && announced.iter().all(|a| l.contains(a))
        })
        .unwrap_or_else(|| panic!("no line with {announced:?}:\n{}", learner.transcript()));
    (learner, victim, pid)
}

/// The learner's Accept carries the id's generation: an actor started by hand in the id of a
/// dead one does not replay the dead one's random streams.
#[test]
fn an_actor_started_by_hand_in_a_dead_actors_id_takes_its_next_generation() {
    let run = Run::new("hgen");
    let (mut learner, victim, _) = kill_the_second_actor(&run, 0, &["respawn limit reached"]);
    let (id, cfg) = (victim.to_string(), run.config());
    let mut hand = Proc::spawn(&["actor", "--run", &run.id, "--id", &id, "--config", &cfg]);
    let line = hand
        .wait_line(Duration::from_secs(20), |l| l.contains(": generation "))
        .unwrap_or_else(|| panic!("the actor did not start:\n{}", hand.transcript()));
    let dead = seeds_in_log(&run.dir.join(format!("actor-{victim}.log")));
    assert_eq!(
        dead.iter().map(|s| s.0).collect::<Vec<_>>(),
        [0],
        "{dead:?}"
    );
    let want = ": generation 1, rollout seed ";
    assert!(line.contains(want), "{line}");
    let seed: u64 = line.split(want).nth(1).unwrap().trim().parse().unwrap();
    assert_ne!(seed, dead[0].1, "the dead actor's streams again");
    run.interrupt(&mut learner);
    let st = hand
        .wait_exit(Duration::from_secs(5))
        .unwrap_or_else(|| panic!("the actor is still running:\n{}", hand.transcript()));
    assert!(st.success(), "{}", hand.transcript());
    run.assert_clean(Duration::from_secs(3));
}

#[test]
fn a_killed_actor_is_respawned_with_its_id_up_to_the_limit() {
    let run = Run::new("resp");
    let (mut learner, victim, first) = kill_the_second_actor(
        &run,
        1,
        &["killed by signal 9", "respawning it (respawn 1 of 1"],
    );
    // The same id joins again, from a new process.
    let line = learner
        .wait_line(Duration::from_secs(20), |l| {
            joined(l) && actor_of(l).is_some_and(|(id, pid)| id == victim && pid != first)
        })
        .unwrap_or_else(|| {
            panic!(
                "the respawned actor did not join:\n{}",
                learner.transcript()
            )
        });
    let (_, second) = actor_of(&line).unwrap();
    // `inspect` shows it: two actors again, one respawn.
    let v = wait_for(
        Duration::from_secs(5),
        "inspect to show the respawn",
        || {
            let v = run.inspect();
            (u(&v["actors_connected"]) == 2 && u(&v["respawns"]) == 1).then_some(v)
        },
    );
    let mine = v["actors"]
        .as_array()
        .unwrap()
        .iter()
        .find(|a| u(&a["id"]) == u64::from(victim))
        .cloned()
        .unwrap();
    assert_eq!(u(&mine["respawns"]), 1, "{v:#}");
    assert_eq!(u(&mine["pid"]), u64::from(second), "{v:#}");
    // Its random streams differ from the dead process's: it does not replay its episodes.
    let seeds = seeds_in_log(&run.dir.join(format!("actor-{victim}.log")));
    assert_eq!(
        seeds.iter().map(|s| s.0).collect::<Vec<_>>(),
        vec![0, 1],
        "{seeds:?}"
    );
    assert_ne!(seeds[0].1, seeds[1].1, "{seeds:?}");
    // Past the limit the learner goes on with the actors it has, and says so.
    signal(second, libc::SIGKILL);
    learner
        .wait_line(Duration::from_secs(5), |l| {
            actor_of(l) == Some((victim, second))
                && l.contains("respawn limit reached (ipc.max_respawns = 1); 1 actor(s) left")
        })
        .unwrap_or_else(|| panic!("the limit was not announced:\n{}", learner.transcript()));
    let a = wait_for(Duration::from_secs(5), "one actor connected", || {
        let v = run.inspect();
        (u(&v["actors_connected"]) == 1).then_some(v)
    });
    wait_for(Duration::from_secs(10), "training to go on", || {
        let b = run.inspect();
        (u(&b["updates"]) > u(&a["updates"]) && u(&b["rows_received"]) > u(&a["rows_received"]))
            .then_some(())
    });
    run.interrupt(&mut learner);
    let s = run.summary();
    let ends: Vec<String> = sessions(&s)
        .iter()
        .filter(|a| u(&a["id"]) == u64::from(victim))
        .map(|a| a["end"].as_str().unwrap_or("").to_string())
        .collect();
    assert_eq!(ends, ["killed", "killed"], "{s:#}");
    run.assert_clean(Duration::from_secs(3));
}

#[test]
fn a_killed_learner_resumes_from_its_last_checkpoint() {
    let run = Run::new("resu");
    let episodes = "150";
    let mut learner = run.train(
        2,
        episodes,
        &[
            "--set",
            "train.checkpoint_every_episodes=20",
            "--set",
            "ipc.max_respawns=0",
        ],
    );
    let pids: Vec<u32> = learner
        .wait_lines(2, Duration::from_secs(20), joined)
        .unwrap_or_else(|| panic!("actors did not join:\n{}", learner.transcript()))
        .iter()
        .filter_map(|l| actor_of(l))
        .map(|a| a.1)
        .collect();
    wait_for(
        Duration::from_secs(60),
        "a checkpoint at episode 40",
        || checkpoint_episodes(&run).filter(|&e| e >= 40),
    );
    // Learner and actors die at once: nobody removes the run's shared memory.
    learner.signal(libc::SIGKILL);
    for &pid in &pids {
        signal(pid, libc::SIGKILL);
    }
    learner.wait_exit(Duration::from_secs(5)).unwrap();
    for &pid in &pids {
        wait_gone(pid, Duration::from_secs(5)).expect("actor gone");
    }
    assert!(!run.files().is_empty(), "a crash leaves files behind");
    let at = checkpoint_episodes(&run).expect("the checkpoint survives the kill");
    let rows_at = u(&run.state()["counters"]["rows_received"]);
    // Without --episodes: the run goes on to its own target, 150.
    let mut resumed = run.resume(2, None, &[]);
    let st = resumed
        .wait_exit(Duration::from_secs(90))
        .unwrap_or_else(|| panic!("the resumed run did not finish:\n{}", resumed.transcript()));
    assert!(st.success(), "{}", resumed.transcript());
    let out = resumed.stdout();
    let want = format!("resuming {} at episode {at},", run.dir.display());
    assert!(
        out.iter().any(|l| l.starts_with(&want)),
        "{want}\n{}",
        resumed.transcript()
    );
    assert!(
        out.iter()
            .any(|l| l.contains("file(s) an earlier process of run")),
        "the crashed run's files were cleaned first:\n{}",
        resumed.transcript()
    );
    // The counters continued from the checkpoint to the end: each episode logged once.
    assert_eq!(checkpoint_episodes(&run), Some(150));
    let metrics = std::fs::read_to_string(run.dir.join("metrics.csv")).unwrap();
    let eps: Vec<u64> = metrics
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(eps, (1..=150).collect::<Vec<u64>>());
    // The learner's row counter went on from the checkpoint's; this process's rows are all
    // accounted for.
    let s = run.summary();
    assert_eq!(s["ipc"]["all_rows_accounted"], true, "{s:#}");
    assert_eq!(
        u(&s["learner"]["rows_received"]),
        rows_at + u(&s["ipc"]["rows_received"]),
        "{s:#}"
    );
    run.assert_clean(Duration::from_secs(3));
}

/// Sends `sig` to a training that is under way and checks the graceful end: exit 0 within
/// 10 s, the signal named, every actor stopped, a checkpoint that resumes.
fn assert_graceful(run: &Run, learner: &mut Proc, sig: libc::c_int, name: &str, actors: &[u32]) {
    let t0 = Instant::now();
    learner.signal(sig);
    let st = learner
        .wait_exit(Duration::from_secs(10))
        .unwrap_or_else(|| panic!("no exit 10 s after {name}:\n{}", learner.transcript()));
    eprintln!(
        "{name}: learner exited {:.0} ms after the signal",
        t0.elapsed().as_secs_f64() * 1e3
    );
    assert!(st.success(), "{name}: {}", learner.transcript());
    let note = format!("interrupted by {name}: training stopped at episode");
    assert!(
        learner.stderr().iter().any(|l| l.contains(&note)),
        "{note}\n{}",
        learner.transcript()
    );
    for &pid in actors {
        assert!(
            wait_gone(pid, Duration::from_secs(1)).is_some(),
            "actor pid {pid} outlived the learner"
        );
    }
    assert!(!run.dir.join("checkpoint.new").exists());
    assert_resumes(run, 10);
}

#[test]
fn sigint_and_sigterm_checkpoint_stop_the_actors_and_exit_0() {
    for (sig, name) in [(libc::SIGINT, "SIGINT"), (libc::SIGTERM, "SIGTERM")] {
        let run = Run::new("sig");
        let mut learner = run.train(2, LONG, &[]);
        let pids: Vec<u32> = learner
            .wait_lines(2, Duration::from_secs(20), joined)
            .unwrap_or_else(|| panic!("actors did not join:\n{}", learner.transcript()))
            .iter()
            .filter_map(|l| actor_of(l))
            .map(|a| a.1)
            .collect();
        wait_for(Duration::from_secs(20), "episodes", || {
            (metrics_rows(&run) >= 5).then_some(())
        });
        assert_graceful(&run, &mut learner, sig, name, &pids);
        let s = run.summary();
        assert_accounted(&s);
        assert!(sessions(&s).iter().all(|a| a["end"] == "left"), "{s:#}");
        run.assert_clean(Duration::from_secs(3));
    }
}

#[test]
fn sigint_and_sigterm_in_process_checkpoint_and_exit_0() {
    for (sig, name) in [(libc::SIGINT, "SIGINT"), (libc::SIGTERM, "SIGTERM")] {
        let run = Run::new("sigp");
        let mut learner = train_in_process(&run, LONG, &[], |_| {});
        wait_for(Duration::from_secs(20), "episodes", || {
            (metrics_rows(&run) >= 5).then_some(())
        });
        assert_graceful(&run, &mut learner, sig, name, &[]);
    }
}

#[test]
fn a_full_disk_while_checkpointing_keeps_the_previous_checkpoint() {
    let run = Run::new("efbig");
    let mut learner = train_in_process(
        &run,
        LONG,
        &["--set", "train.checkpoint_every_episodes=20"],
        |cmd| {
            // SAFETY: signal(2) is async-signal-safe; ignoring SIGXFSZ survives exec, so a
            // write past RLIMIT_FSIZE fails with EFBIG instead of killing the learner.
            unsafe {
                cmd.pre_exec(|| {
                    libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
                    Ok(())
                });
            }
        },
    );
    wait_for(Duration::from_secs(30), "a first checkpoint", || {
        checkpoint_episodes(&run)
    });
    // The disk is full for files over 128 KiB: the model (about 260 KiB) no longer fits;
    // metrics.csv (a few KiB) still does.
    let limit = libc::rlimit {
        rlim_cur: 128 << 10,
        rlim_max: libc::RLIM_INFINITY,
    };
    // SAFETY: prlimit with a valid pid and a valid, initialised rlimit; no old value asked.
    let rc = unsafe {
        libc::prlimit(
            learner.pid() as libc::pid_t,
            libc::RLIMIT_FSIZE,
            &limit,
            std::ptr::null_mut(),
        )
    };
    assert_eq!(rc, 0, "prlimit: {}", std::io::Error::last_os_error());
    let st = learner
        .wait_exit(Duration::from_secs(60))
        .unwrap_or_else(|| panic!("training did not stop:\n{}", learner.transcript()));
    assert!(!st.success(), "{}", learner.transcript());
    let kept = checkpoint_episodes(&run).expect("the previous checkpoint is still there");
    let err = learner.stderr();
    let warnings: Vec<&String> = err
        .iter()
        .filter(|l| l.starts_with("uavnes: warning: checkpoint at episode"))
        .collect();
    assert_eq!(warnings.len(), 3, "{}", learner.transcript());
    for (i, w) in warnings.iter().enumerate() {
        assert!(w.contains(&format!("({} of 3 in a row)", i + 1)), "{w}");
        assert!(w.contains("checkpoint.new/model.safetensors"), "{w}");
        assert!(w.contains("File too large"), "{w}");
        assert!(
            w.contains(&format!("the checkpoint of episode {kept} is kept")),
            "{w}"
        );
    }
    let last = err.last().unwrap();
    assert!(
        last.starts_with("uavnes: error: 3 checkpoints failed in a row"),
        "{last}"
    );
    assert!(last.contains("File too large"), "{last}");
    assert!(!run.dir.join("checkpoint.new").exists());
    assert_resumes(&run, 10);
}

#[test]
fn clean_removes_a_dead_runs_files_and_refuses_a_live_run() {
    let run = Run::new("clean");
    let mut learner = run.train(1, LONG, &["--set", "ipc.max_respawns=0"]);
    let line = learner
        .wait_line(Duration::from_secs(20), joined)
        .unwrap_or_else(|| panic!("actor 0 did not join:\n{}", learner.transcript()));
    let (_, actor) = actor_of(&line).unwrap();
    let mut refused = Proc::spawn(&["clean", "--run", &run.id]);
    let st = refused.wait_exit(Duration::from_secs(10)).unwrap();
    assert!(!st.success(), "{}", refused.transcript());
    let err = refused.stderr();
    assert_eq!(err.len(), 1, "{err:#?}");
    assert!(
        err[0].contains(&format!("run {} is live", run.id)),
        "{}",
        err[0]
    );
    assert!(
        matches!(learner.child.try_wait(), Ok(None)),
        "the run is untouched"
    );
    // Both die at once: their files stay.
    signal(actor, libc::SIGKILL);
    learner.signal(libc::SIGKILL);
    learner.wait_exit(Duration::from_secs(5)).unwrap();
    wait_gone(actor, Duration::from_secs(5)).expect("actor gone");
    let left = run.files();
    assert!(!left.is_empty(), "a crash leaves files behind");
    let mut list = Proc::spawn(&["clean"]);
    assert!(list.wait_exit(Duration::from_secs(10)).unwrap().success());
    assert!(
        list.stdout()
            .iter()
            .any(|l| l.starts_with(&format!("run {}: dead,", run.id))),
        "{}",
        list.transcript()
    );
    assert!(!run.files().is_empty(), "listing removes nothing");
    let mut clean = Proc::spawn(&["clean", "--run", &run.id]);
    let st = clean.wait_exit(Duration::from_secs(10)).unwrap();
    assert!(st.success(), "{}", clean.transcript());
    let out = clean.stdout();
    let removed = out.iter().filter(|l| l.starts_with("removed ")).count();
    assert!(removed >= 1, "{}", clean.transcript());
    assert!(
        out.iter()
            .any(|l| l.starts_with(&format!("run {}: removed {removed} file(s)", run.id))),
        "{}",
        clean.transcript()
    );
    run.assert_clean(Duration::from_secs(1));
}

#[test]
fn an_actor_id_already_taken_is_refused() {
    let run = Run::new("idtk");
    let mut learner = run.train(1, LONG, &[]);
    let line = learner
        .wait_line(Duration::from_secs(20), joined)
        .unwrap_or_else(|| panic!("actor 0 did not join:\n{}", learner.transcript()));
    let (id, pid) = actor_of(&line).unwrap();
    let cfg = run.config();
    let id_s = id.to_string();
    let mut dup = Proc::spawn(&["actor", "--run", &run.id, "--id", &id_s, "--config", &cfg]);
    let st = dup
        .wait_exit(Duration::from_secs(20))
        .unwrap_or_else(|| panic!("the second actor did not exit:\n{}", dup.transcript()));
    assert!(!st.success(), "{}", dup.transcript());
    let err: Vec<String> = dup
        .stderr()
        .into_iter()
        .filter(|l| !l.trim().is_empty())
        .collect();
    assert_eq!(err.len(), 1, "one line: {err:#?}");
    assert!(
        err[0].starts_with("uavnes: error:") && err[0].contains("taken"),
        "{}",
        err[0]
    );
    assert!(err[0].contains(&format!("actor {id}")) || err[0].contains(&format!("id {id}")));
    // The first actor of that id is untouched and still delivering.
    let a = run.inspect();
    let first = |v: &serde_json::Value| {
        v["actors"]
            .as_array()
            .unwrap()
            .iter()
            .find(|a| u(&a["id"]) == u64::from(id))
            .cloned()
            .unwrap()
    };
    assert_eq!(u(&first(&a)["pid"]), u64::from(pid));
    assert_eq!(u(&a["actors_connected"]), 1, "{a:#}");
    wait_for(Duration::from_secs(10), "actor 0 to go on", || {
        let b = run.inspect();
        (u(&first(&b)["rows"]) > u(&first(&a)["rows"])).then_some(())
    });
    run.interrupt(&mut learner);
    run.assert_clean(Duration::from_secs(3));
}

/// A learner of the tiny scenario, for checkpoint files without a training.
fn tiny_learner(dir: &Path) -> uavnes_learner::train::Learner {
    let mut b = uavnes_shared::config::ConfigBuilder::new();
    for kv in TINY.iter().filter(|a| **a != "--set") {
        b = b.set(kv);
    }
    uavnes_learner::train::Learner::new(b.build().unwrap(), 1, dir.to_path_buf()).unwrap()
}

#[test]
fn a_checkpoint_swap_cut_short_by_a_crash_leaves_a_complete_checkpoint() {
    use uavnes_learner::train::checkpoint::{self, read_state, save};
    let run = Run::new("swap");
    let other = Run::new("swap");
    let mut l = tiny_learner(&run.dir);
    let episodes = |dir: &Path| read_state(dir).unwrap().counters.episodes;
    l.counters.episodes = 10;
    save(&run.dir, &l).unwrap();
    // A complete newer checkpoint, as `checkpoint.new/` is before the renames start.
    l.counters.episodes = 20;
    save(&other.dir, &l).unwrap();
    let new = run.dir.join("checkpoint.new");
    let old = run.dir.join("checkpoint.old");
    let cur = run.dir.join("checkpoint");

    // Crash between the two renames: `checkpoint/` is gone, the new one is complete.
    std::fs::rename(&cur, &old).unwrap();
    std::fs::rename(other.dir.join("checkpoint"), &new).unwrap();
    assert_eq!(episodes(&run.dir), 20);
    assert!(!old.exists() && !new.exists());
    checkpoint::load(&run.dir, &mut tiny_learner(&run.dir)).unwrap();

    // Crash while `checkpoint.new/` is being written: the current one stays the one read,
    // and the next checkpoint clears the partial one.
    std::fs::create_dir_all(&new).unwrap();
    std::fs::write(new.join("model.safetensors"), b"\x10\x00").unwrap();
    assert_eq!(episodes(&run.dir), 20);
    checkpoint::load(&run.dir, &mut tiny_learner(&run.dir)).unwrap();
    l.counters.episodes = 30;
    save(&run.dir, &l).unwrap();
    assert_eq!(episodes(&run.dir), 30);
    assert!(!old.exists() && !new.exists());

    // Crash after `checkpoint/` became `checkpoint.old/` with `checkpoint.new/` lost: the old
    // one comes back.
    std::fs::rename(&cur, &old).unwrap();
    assert_eq!(episodes(&run.dir), 30);
    checkpoint::load(&run.dir, &mut tiny_learner(&run.dir)).unwrap();
}
