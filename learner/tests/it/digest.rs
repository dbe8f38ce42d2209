//! The default run's behaviour, pinned: a short in-process training at seed 3 and its
//! evaluation against the baselines on 3 episodes give this digest. Its numbers are those of the
//! tree before the redesign (its `eval.json`, compared field for field), with each episode's
//! flight figures added. A change of any number the run computes, in the environment, the
//! actors, the learner or the evaluation, fails it.

use uavnes_learner::extensions::Extensions;
use uavnes_shared::Config;
use uavnes_testkit::pinned_run_digest;

/// The digest of the default run (60 episodes, 2 actor threads, seed 3, 3 evaluation episodes).
const DEFAULT_DIGEST: u64 = 6405998372713004793;

#[test]
fn the_default_run_evaluates_as_before() {
    let (d, coverage) = pinned_run_digest(&Config::default_scenario(), &Extensions::CORE, "core");
    assert_eq!(
        d,
        DEFAULT_DIGEST,
        "the default run's evaluation drifted: {:.4} % coverage",
        100.0 * coverage
    );
}
