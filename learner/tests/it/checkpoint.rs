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
    let mut t = InProcess::start(c, &l.spec, &l.actor_shape(), 1, 7);
    l.run(&mut t, episodes, |_, _| {}).unwrap();
    t.stop();
    l
}

fn bits(x: &[f32]) -> Vec<u32> {
    x.iter().map(|v| v.to_bits()).collect()
}

/// Every actor and critic, target, Adam moment and step count of `a` and `b`, bit for bit.
fn assert_bit_identical(a: &Learner, b: &Learner) {
    let (ma, mb) = (&a.maddpg, &b.maddpg);
    assert_eq!(ma.actors.len(), mb.actors.len());
    assert_eq!(ma.critics.len(), mb.critics.len());
    let nets = |m: &'static str,
                x: &uavnes_learner::maddpg::TrainedNet,
                y: &uavnes_learner::maddpg::TrainedNet| {
        assert_eq!(bits(x.net.params()), bits(y.net.params()), "{m}");
        assert_eq!(
            bits(x.target.params()),
            bits(y.target.params()),
            "{m} target"
        );
        assert_eq!(x.opt.moments(), y.opt.moments(), "{m} Adam moments");
        assert_eq!(x.opt.step_count(), y.opt.step_count(), "{m} Adam steps");
    };
    for (x, y) in ma.actors.iter().zip(&mb.actors) {
        nets("actor", x, y);
    }
    for (x, y) in ma.critics.iter().zip(&mb.critics) {
        nets("critic", x, y);
    }
}

#[test]
fn checkpoint_round_trip_is_bit_identical_and_keeps_counters() {
    let c = tiny();
    let dir = tmp_dir("ckpt");
    let l = train(&c, &dir, 12);
    let mut fresh = Learner::new(c.clone(), 99, dir.clone()).unwrap();
    checkpoint::load(&dir, &mut fresh).unwrap();
    assert_eq!(fresh.counters, l.counters);
    assert_bit_identical(&l, &fresh);
    // A resumed run continues from the stored counters.
    let mut t = InProcess::start(&c, &fresh.spec, &fresh.actor_shape(), 1, 7);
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

/// The file holds every agent's actor and critic under PyTorch-style names, and `eval
/// --checkpoint` reads exactly the actors the learner publishes.
#[test]
fn the_checkpoint_names_each_agents_networks_and_load_actors_reads_them() {
    let c = tiny();
    let dir = tmp_dir("names");
    let l = train(&c, &dir, 12);
    assert!(l.counters.updates > 0, "no update ran");
    let blob = std::fs::read(dir.join(checkpoint::MODEL_FILE)).unwrap();
    let st = safetensors::SafeTensors::deserialize(&blob).unwrap();
    let names: Vec<String> = st.names().into_iter().map(String::from).collect();
    for i in 0..l.layout.dims.n_uavs {
        for name in [
            "actor.0.weight",
            "actor_target.0.bias",
            "actor_adam.exp_avg",
            "critic.1.weight",
            "critic_target.2.bias",
            "critic_adam.exp_avg_sq",
        ] {
            assert!(
                names.contains(&format!("agents.{i}.{name}")),
                "no agents.{i}.{name} in {names:?}"
            );
        }
    }
    let actors =
        checkpoint::load_actors(&dir, &uavnes_learner::extensions::Extensions::CORE).unwrap();
    let mut p = Vec::new();
    l.maddpg.actor_params(&mut p);
    assert_eq!(bits(&actors.params), bits(&p));
    assert_eq!(
        actors.params.len(),
        actors.shape.n_params() * l.layout.dims.n_uavs
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
