//! MADDPG learns: on the default scenario with small networks and a CI-sized budget (300
//! episodes, ~3 500 updates), its reward per step rises clearly above the Random policy's on the
//! same evaluation episodes. Seeded; one actor thread.

use uavnes_actor::{ActorNets, Decentralised};
use uavnes_envsim::baselines;
use uavnes_envsim::evaluation::evaluate;
use uavnes_learner::train::Learner;
use uavnes_learner::train::in_process::InProcess;
use uavnes_shared::config::ConfigBuilder;

#[test]
fn maddpg_reward_rises_clearly_above_random() {
    let c = ConfigBuilder::new()
        .set("maddpg.actor_hidden=[64, 64]")
        .set("maddpg.critic_hidden=[128, 128]")
        .set("maddpg.batch_size=128")
        .set("maddpg.critic_input=joint_observations")
        .set("rate_limiter.samples_per_insert=16")
        .build()
        .unwrap();
    let dir = std::env::temp_dir().join(format!("uavnes-test-learning-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut l = Learner::new(c.clone(), 11, dir.clone()).unwrap();
    let mut t = InProcess::start(&c, &l.spec, &l.actor_shape(), 1, 11);
    l.run(&mut t, 300, |_, _| {}).unwrap();
    t.stop();
    assert_eq!(l.counters.rows_dropped, 0);
    let mut p = Vec::new();
    l.maddpg.actor_params(&mut p);
    let nets = ActorNets::from_flat(&l.actor_shape(), l.layout.dims.n_uavs, &p, 1).unwrap();
    let mut trained = Decentralised::new(nets, l.layout.dims.obs);
    let learned = evaluate(&c, &mut trained, 10, 5, |_| {}).summary();
    let mut random = baselines::by_name("random", &c).unwrap();
    let rand = evaluate(&c, random.as_mut(), 10, 5, |_| {}).summary();
    eprintln!(
        "MADDPG reward/step {:.4}, coverage {:.4}; random {:.4}, {:.4}",
        learned.reward_per_step.mean,
        learned.coverage.mean,
        rand.reward_per_step.mean,
        rand.coverage.mean
    );
    assert!(
        learned.reward_per_step.mean > rand.reward_per_step.mean + 0.03,
        "MADDPG reward {:?} vs random {:?}",
        learned.reward_per_step,
        rand.reward_per_step
    );
    assert!(
        learned.coverage.mean > rand.coverage.mean,
        "coverage {:?} vs {:?}",
        learned.coverage,
        rand.coverage
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
