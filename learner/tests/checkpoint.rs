//! Checkpoints of a short in-process training round-trip, resume and refuse bad input.

use uavnes_learner::train::in_process::InProcess;
use uavnes_learner::train::{Learner, checkpoint};
use uavnes_shared::Config;
use uavnes_shared::config::ConfigBuilder;

fn tiny() -> Config {
    ConfigBuilder::new()
        .text(
            "tiny",
            r#"
[episode]
steps = 50
[users]
count = 40
[uav]
count = 2
[maddpg]
actor_hidden = [64, 64]
critic_hidden = [64, 64]
batch_size = 64
actor_lr = 1e-3
updates_per_publish = 5
[replay]
capacity = 8192
[rate_limiter]
min_size_to_sample = 512
samples_per_insert = 16.0
error_buffer = 1024.0
[ipc]
batch_rows = 16
"#,
        )
        .build()
        .unwrap()
}

fn tmp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("uavnes-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn train(c: &Config, dir: &std::path::Path, episodes: u64) -> Learner {
    let mut l = Learner::new(c.clone(), 7, dir.to_path_buf()).unwrap();
    let mut t = InProcess::start(c, &l.layout, &l.actor_shape(), 1, 7);
    l.run(&mut t, episodes, |_, _| {}).unwrap();
    t.stop();
    l
}

#[test]
fn checkpoint_round_trip_is_bit_identical_and_keeps_counters() {
    let c = tiny();
    let dir = tmp_dir("ckpt");
    let l = train(&c, &dir, 12);
    let mut fresh = Learner::new(c.clone(), 99, dir.clone()).unwrap();
    checkpoint::load(&dir, &mut fresh).unwrap();
    assert_eq!(fresh.counters, l.counters);
    for (a, b) in l.maddpg.agents.iter().zip(&fresh.maddpg.agents) {
        for (x, y) in [
            (&a.actor, &b.actor),
            (&a.critic, &b.critic),
            (&a.actor_target, &b.actor_target),
            (&a.critic_target, &b.critic_target),
        ] {
            assert!(
                x.params()
                    .iter()
                    .zip(y.params())
                    .all(|(p, q)| p.to_bits() == q.to_bits())
            );
        }
        assert_eq!(a.critic_opt.moments(), b.critic_opt.moments());
        assert_eq!(a.actor_opt.step_count(), b.actor_opt.step_count());
    }
    // A resumed run continues from the stored counters.
    let mut t = InProcess::start(&c, &fresh.layout, &fresh.actor_shape(), 1, 7);
    let before = fresh.counters;
    fresh.run(&mut t, before.episodes + 4, |_, _| {}).unwrap();
    t.stop();
    assert!(fresh.counters.episodes >= before.episodes + 4);
    assert!(fresh.counters.updates >= before.updates);
    let lines = std::fs::read_to_string(dir.join("metrics.csv"))
        .unwrap()
        .lines()
        .count();
    assert_eq!(
        lines as u64,
        1 + fresh.counters.episodes,
        "one header + one row per episode, appended on resume"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn checkpoint_of_another_config_is_refused() {
    let c = tiny();
    let dir = tmp_dir("other");
    train(&c, &dir, 3);
    let other = ConfigBuilder::new()
        .text("t", &c.to_toml())
        .set("uav.altitude_m=120")
        .build()
        .unwrap();
    let mut l = Learner::new(other, 1, dir.clone()).unwrap();
    let e = checkpoint::load(&dir, &mut l).unwrap_err();
    assert!(
        matches!(e, checkpoint::CheckpointError::Fingerprint { .. }),
        "{e}"
    );
    // Truncated model file: a clear error, not a panic.
    let model = dir.join(checkpoint::MODEL_FILE);
    let bytes = std::fs::read(&model).unwrap();
    std::fs::write(&model, &bytes[..bytes.len() / 2]).unwrap();
    let mut l = Learner::new(c, 1, dir.clone()).unwrap();
    let e = checkpoint::load(&dir, &mut l).unwrap_err();
    assert!(
        matches!(e, checkpoint::CheckpointError::Model { .. }),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
