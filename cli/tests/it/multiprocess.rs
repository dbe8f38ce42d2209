//! End-to-end tests of multi-process training over iceoryx2 with real processes of the real
//! binary (the `uavnes` CLI of this package): the learner spawns its actors
//! as copies of itself, exactly as `uavnes train --actors N` does for a user.
//!
//! Every test uses its own run id and run directory, so tests run in parallel without seeing
//! each other, and each checks that no file of its run is left in /dev/shm or /tmp/iceoryx2.
//! The scenario is tiny (40 users, 30-step episodes, small networks) so a run takes seconds on
//! the 2-core machine; long trainings are ended with SIGINT once the test has seen what it needs.

use std::thread;
use std::time::{Duration, Instant};

use crate::harness::*;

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
    // No respawn: the learner goes on with the actor it has (respawns: tests/tests/faults.rs).
    let mut learner = run.train(2, LONG, &["--set", "ipc.max_respawns=0"]);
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
    // The CLI returns only once the learner has answered the request.
    assert!(
        up.stdout()
            .iter()
            .any(|l| l.contains("is scaling to 3 actor(s)")),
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
