//! `maddpg.share_actor = true` end to end with the real binary: one actor network for every
//! UAV is trained in process, checkpointed once, evaluated by `eval --checkpoint` exactly as
//! `train` evaluated it, and carried over iceoryx2 to actor processes that act with it.

use std::path::Path;
use std::time::Duration;

use uavnes_learner::train::checkpoint;
use uavnes_tests::harness::*;

const SHARE: [&str; 2] = ["--set", "maddpg.share_actor=true"];

/// Runs the binary to its end (60 s at most) and asserts it succeeded.
fn ok(args: &[&str]) -> Proc {
    let mut p = Proc::spawn(args);
    let st = p
        .wait_exit(Duration::from_secs(60))
        .unwrap_or_else(|| panic!("uavnes {args:?} ran past 60 s"));
    assert!(st.success(), "uavnes {args:?} failed:\n{}", p.transcript());
    p
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

#[test]
fn a_shared_actor_trains_in_process_and_its_checkpoint_evaluates_the_same() {
    let dir = unique_path("share-inproc");
    let d = s(&dir);
    let mut args = vec![
        "train",
        "--in-process",
        "--actors",
        "1",
        "--episodes",
        "16",
        "--seed",
        "7",
        "--eval-episodes",
        "2",
        "--out",
        &d,
    ];
    args.extend_from_slice(TINY);
    args.extend_from_slice(&SHARE);
    let train = ok(&args);
    assert!(
        train.stdout().iter().any(|l| l.starts_with("maddpg ")),
        "no MADDPG row in the table:\n{}",
        train.transcript()
    );
    // The checkpoint holds one actor network, and every agent acts with it.
    let actors = checkpoint::load_actors(&dir).unwrap();
    assert!(actors.map.shared, "{:?}", actors.map);
    assert!(actors.dims.n_uavs >= 2);
    assert_eq!(actors.params.len(), actors.shape.n_params());
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join(checkpoint::STATE_FILE)).unwrap())
            .unwrap();
    assert!(
        state["counters"]["updates"].as_u64().unwrap() > 0,
        "{state:#}"
    );
    // `eval --checkpoint` rebuilds the policy from the file: the same numbers as the
    // in-memory evaluation that ended `train`.
    let out = unique_path("share-eval");
    let o = s(&out);
    ok(&["eval", "--checkpoint", &d, "--episodes", "2", "--out", &o]);
    let csv = |p: &Path| std::fs::read(p.join("eval.csv")).unwrap();
    assert_eq!(csv(&out), csv(&dir));
    std::fs::remove_dir_all(&dir).unwrap();
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn actor_processes_act_with_the_one_published_network() {
    let run = Run::new("shr");
    let mut learner = run.train(1, "40", &SHARE);
    let st = learner
        .wait_exit(Duration::from_secs(60))
        .expect("training ends");
    assert!(st.success(), "{}", learner.transcript());
    let s = run.summary();
    assert_accounted(&s);
    assert_eq!(u(&s["learner"]["episodes"]), 40);
    let a = sessions(&s);
    assert_eq!(
        a.len(),
        1,
        "an actor that refused the weights is respawned: {s:#}"
    );
    assert_eq!(a[0]["end"], "left");
    assert!(u(&a[0]["rows_received"]) > 0);
    assert!(u(&run.state()["counters"]["updates"]) > 0);
    run.assert_clean(Duration::from_secs(2));
}
