//! The standard "the same seed and actor count give the same run": with `train.lockstep` (the
//! default) two multi-process runs of one seed write bit-identical weights and the same
//! per-episode log, and so does the same run in process, whatever the learner's update threads.
//! A third seed must differ, so the comparison can fail.

use std::time::Duration;

use crate::harness::*;

const EPISODES: &str = "120";

/// Trains `run` with 2 actors on `seed` (over shared memory, or as threads) and `threads`
/// update threads; returns its final `model.safetensors` and its `metrics.csv` without the
/// wall-time column.
fn trained(run: &Run, seed: &str, in_process: bool, threads: &str) -> (Vec<u8>, Vec<String>) {
    let mut learner = if in_process {
        let dir = run.dir.display().to_string();
        let mut args = vec![
            "train",
            "--in-process",
            "--out",
            &dir,
            "--actors",
            "2",
            "--episodes",
            EPISODES,
            "--eval-episodes",
            "0",
            "--seed",
            seed,
            "--learner-threads",
            threads,
        ];
        args.extend_from_slice(TINY);
        Proc::spawn(&args)
    } else {
        run.train(2, EPISODES, &["--seed", seed, "--learner-threads", threads])
    };
    let st = learner
        .wait_exit(Duration::from_secs(120))
        .expect("training ends");
    assert!(st.success(), "{}", learner.transcript());
    let model = std::fs::read(run.dir.join("checkpoint/model.safetensors")).unwrap();
    let metrics = std::fs::read_to_string(run.dir.join("metrics.csv")).unwrap();
    let header: Vec<&str> = metrics.lines().next().unwrap().split(',').collect();
    let wall = header.iter().position(|h| *h == "wall_s").expect("wall_s");
    let rows = metrics
        .lines()
        .map(|l| {
            let mut f: Vec<&str> = l.split(',').collect();
            f.remove(wall);
            f.join(",")
        })
        .collect();
    run.assert_clean(Duration::from_secs(2));
    (model, rows)
}

#[test]
fn the_same_seed_gives_the_same_run_over_shared_memory_and_in_process() {
    let (a, b, c, d) = (
        Run::new("rpa"),
        Run::new("rpb"),
        Run::new("rpc"),
        Run::new("rpd"),
    );
    let first = trained(&a, "21", false, "1");
    let second = trained(&b, "21", false, "2");
    assert_eq!(
        first.1.len(),
        1 + 120,
        "one metrics row per episode (header first)"
    );
    assert!(
        first.0 == second.0,
        "two runs of seed 21 (1 and 2 update threads): the weights differ"
    );
    assert_eq!(first.1, second.1, "two runs of seed 21: the logs differ");
    let in_process = trained(&c, "21", true, "3");
    assert!(
        first.0 == in_process.0,
        "seed 21 in process: the weights differ from the multi-process run's"
    );
    assert_eq!(first.1, in_process.1);
    let other = trained(&d, "22", false, "2");
    assert!(
        first.0 != other.0,
        "seeds 21 and 22 trained the same weights"
    );
}
