//! The default run's behaviour, pinned: a short in-process training at seed 3 and its
//! evaluation against the baselines on 3 episodes give this digest. Its numbers are those of the
//! tree before the redesign (its `eval.json`, compared field for field), with each episode's
//! flight figures added. A change of any number the run computes, in the environment, the
//! actors, the learner or the evaluation, fails it.

use uavnes_learner::extensions::Extensions;
use uavnes_learner::policy_evaluation::{actors_of, all_policies, digest, evaluate_policies};
use uavnes_learner::train::Learner;
use uavnes_learner::train::in_process::InProcess;
use uavnes_shared::Config;

/// The digest of the default run (60 episodes, 2 actor threads, seed 3, 3 evaluation episodes).
const DEFAULT_DIGEST: u64 = 6405998372713004793;

#[test]
fn the_default_run_evaluates_as_before() {
    let dir = std::env::temp_dir().join(format!("uavnes-digest-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let c = Config::default_scenario();
    let ext = Extensions::CORE;
    let mut l = Learner::with_extensions(c.clone(), &ext, 3, dir.clone()).unwrap();
    let mut t = InProcess::start(&c, &l.spec, &l.actor_shape(), 2, 3);
    l.run(&mut t, 60, |_, _| {}).unwrap();
    t.stop();
    let results = evaluate_policies(
        &c,
        &l.spec.env,
        &all_policies(),
        Some(&actors_of(&l)),
        3,
        3,
        |_, _| {},
    )
    .unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(
        digest(&results),
        DEFAULT_DIGEST,
        "the default run's evaluation drifted: {:.4} % coverage",
        100.0 * results[0].summary().coverage.mean
    );
}
