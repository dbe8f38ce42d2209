//! `Maddpg::update` against what the paper's update must do: the actor follows its critic, the
//! TD target bootstraps with each row's own discount, the priorities are max_i |δ_i| + ε, and
//! a batch that would train on garbage is refused.

use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use uavnes_learner::maddpg::{Maddpg, UpdateError};
use uavnes_learner::replay::SampleBatch;
use uavnes_shared::config::{Config, ConfigBuilder};
use uavnes_shared::nn::Scratch;
use uavnes_shared::transition::RowLayout;
use uavnes_testkit::{max_diff, random_batch};

fn small(sets: &[&str]) -> Config {
    let mut b = ConfigBuilder::new()
        .set("users.count=10")
        .set("layout.rings=0")
        .set("maddpg.actor_hidden=[16]")
        .set("maddpg.critic_hidden=[32]");
    for s in sets {
        b = b.set(s);
    }
    b.build().unwrap()
}

fn rng(seed: u64) -> Xoshiro256PlusPlus {
    Xoshiro256PlusPlus::seed_from_u64(seed)
}

/// Mean |μ_0(o)| over `test`'s observations.
fn mean_abs_action(m: &Maddpg, test: &SampleBatch) -> f32 {
    let l = &m.layout;
    let net = &m.actors[0].net;
    let mut sc = Scratch::new(net.shape());
    let mut out = [0f32; 3];
    let mut sum = 0.0;
    for r in test.rows.chunks(l.len) {
        net.forward_one(&r[l.agent_obs(0)], &mut sc, &mut out);
        sum += out.iter().map(|x| x.abs()).sum::<f32>() / 3.0;
    }
    sum / test.len() as f32
}

/// On rows whose reward is −‖a_0‖² (γ = 0, so Q_0 is the reward itself), actor 0 learns to
/// take small actions: the deterministic policy gradient through the critic.
#[test]
fn the_actor_follows_its_critic_towards_better_actions() {
    let c = small(&["maddpg.gamma=0.0", "maddpg.actor_lr=1e-3"]);
    let l = RowLayout::from_config(&c);
    let mut rng = rng(3);
    let mut m = Maddpg::new(&c, l.clone(), &mut rng);
    // Start the actor far from zero actions: every weight ×20.
    m.actors[0]
        .net
        .params_mut()
        .iter_mut()
        .for_each(|p| *p *= 20.0);
    let test = random_batch(&l, &c, &mut rng, 256, |_| 0.0);
    let before = mean_abs_action(&m, &test);
    let mut priorities = Vec::new();
    for _ in 0..3000 {
        let batch = random_batch(&l, &c, &mut rng, 32, |row| {
            -row[l.agent_action(0)].iter().map(|x| x * x).sum::<f32>()
        });
        m.update(&batch, &mut priorities).unwrap();
    }
    let after = mean_abs_action(&m, &test);
    assert!(after < 0.5 * before, "mean |a| {before} → {after}");
}

/// Critic 0 after one update on `batch` with config `c`, from the same initial networks.
fn critic_0_after_update(c: &Config, batch: &SampleBatch) -> Vec<f32> {
    let mut m = Maddpg::new(c, RowLayout::from_config(c), &mut rng(7));
    m.update(batch, &mut Vec::new()).unwrap();
    m.critics[0].net.params().to_vec()
}

/// y_i = r_i + γ_row Q'_i: each row brings its own discount (a window of the n-step rollout
/// cut short by the episode's end spans fewer steps); the config's γ is the actors' business,
/// not the update's.
#[test]
fn the_target_bootstraps_with_each_rows_own_discount() {
    let c = small(&[]);
    let l = RowLayout::from_config(&c);
    let batch = random_batch(&l, &c, &mut rng(4), 32, |_| 0.3);
    let plain = critic_0_after_update(&c, &batch);
    let other_gamma = small(&["maddpg.gamma=0.5", "maddpg.n_step=3"]);
    assert_eq!(
        max_diff(&plain, &critic_0_after_update(&other_gamma, &batch)),
        0.0,
        "the update reads γ_row only"
    );
    let mut cut = batch.clone();
    for row in cut.rows.chunks_exact_mut(l.len).step_by(2) {
        row[l.discount] = 0.5;
    }
    assert!(
        max_diff(&plain, &critic_0_after_update(&c, &cut)) > 0.0,
        "γ_row = 0.5 on half the rows changes y_i"
    );
}

/// The new priority of a row is max_i |Q_i(x, a) − y_i| + ε, computed before the critics step:
/// with γ = 0, y_i = r_i, so |δ_i| is what a critic's own forward gives.
#[test]
fn priorities_are_the_largest_td_error_over_the_agents_plus_epsilon() {
    let c = small(&["maddpg.gamma=0.0"]);
    let l = RowLayout::from_config(&c);
    let mut g = rng(9);
    let mut batch = random_batch(&l, &c, &mut g, 16, |_| 0.0);
    // Another reward per agent, so each agent's δ differs.
    for row in batch.rows.chunks_exact_mut(l.len) {
        for i in 0..l.dims.n_uavs {
            row[l.reward.start + i] = g.random::<f32>() * 2.0 - 1.0;
        }
    }
    let mut m = Maddpg::new(&c, l.clone(), &mut rng(2));
    let before = m.clone();
    let mut priorities = Vec::new();
    m.update(&batch, &mut priorities).unwrap();
    let mut cache = uavnes_shared::nn::Cache::default();
    for (r, row) in batch.rows.chunks_exact(l.len).enumerate() {
        let mut x = row[l.obs.clone()].to_vec();
        x.extend_from_slice(&row[l.action.clone()]);
        let worst = (0..l.dims.n_uavs)
            .map(|i| {
                let q = before.critics[i].net.forward(&x, 1, &mut cache)[0];
                (q - row[l.reward.start + i]).abs()
            })
            .fold(0.0f32, f32::max);
        let want = f64::from(worst) + c.replay.epsilon;
        assert!(
            (priorities[r] - want).abs() < 1e-6,
            "row {r}: priority {} vs {want}",
            priorities[r]
        );
    }
}

#[test]
fn a_batch_of_the_wrong_shape_is_refused_and_changes_nothing() {
    let c = small(&[]);
    let l = RowLayout::from_config(&c);
    let mut m = Maddpg::new(&c, l.clone(), &mut rng(1));
    let mut batch = random_batch(&l, &c, &mut rng(2), 8, |_| 0.1);
    batch.rows.pop();
    let before = m.critics[0].net.params().to_vec();
    let e = m.update(&batch, &mut Vec::new()).unwrap_err();
    assert!(matches!(e, UpdateError::BatchShape { .. }), "{e}");
    assert_eq!(m.critics[0].net.params(), &before[..]);
    assert_eq!(m.updates, 0);
}

/// Agents' steps on several threads change which thread computes, not what: after updates on
/// the same batches every network, target and optimiser state, the priorities and the losses
/// equal the one-thread update's, bit for bit.
#[test]
fn agents_on_several_threads_update_bit_for_bit_as_on_one() {
    let c = small(&["uav.count=3"]);
    let l = RowLayout::from_config(&c);
    let batches: Vec<SampleBatch> = (0..4)
        .map(|k| random_batch(&l, &c, &mut rng(20 + k), 32, |row| row[0] * 0.5))
        .collect();
    let run = |threads: usize| {
        let mut m = Maddpg::new(&c, l.clone(), &mut rng(5));
        m.set_threads(threads);
        let mut out = Vec::new();
        for b in &batches {
            let mut p = Vec::new();
            let s = m.update(b, &mut p).unwrap();
            out.push((p, s));
        }
        (m, out)
    };
    let (one, one_out) = run(1);
    for threads in [2, 3, 8] {
        let (many, many_out) = run(threads);
        assert_eq!(many.threads(), threads);
        assert_eq!(
            one_out, many_out,
            "{threads} threads: priorities and losses"
        );
        for (a, b) in one
            .actors
            .iter()
            .chain(&one.critics)
            .zip(many.actors.iter().chain(&many.critics))
        {
            assert_eq!(a.net.params(), b.net.params(), "{threads} threads: weights");
            assert_eq!(
                a.target.params(),
                b.target.params(),
                "{threads} threads: targets"
            );
            assert_eq!(a.opt.step_count(), b.opt.step_count());
        }
    }
}

/// A non-finite loss is refused with the first failing agent's index, whichever thread ran it.
#[test]
fn a_nonfinite_loss_names_the_first_agent_on_any_thread_count() {
    let c = small(&["uav.count=3"]);
    let l = RowLayout::from_config(&c);
    let mut batch = random_batch(&l, &c, &mut rng(7), 16, |_| 0.0);
    for row in batch.rows.chunks_exact_mut(l.len) {
        row[l.reward.start + 1] = f32::INFINITY;
        row[l.reward.start + 2] = f32::NAN;
    }
    for threads in [1, 3] {
        let mut m = Maddpg::new(&c, l.clone(), &mut rng(1));
        m.set_threads(threads);
        let actors: Vec<Vec<f32>> = m.actors.iter().map(|a| a.net.params().to_vec()).collect();
        match m.update(&batch, &mut Vec::new()) {
            Err(UpdateError::NonFinite {
                agent: 1,
                what: "critic loss",
                ..
            }) => {}
            other => panic!("{threads} threads: {other:?}"),
        }
        for (a, before) in m.actors.iter().zip(&actors) {
            assert_eq!(
                a.net.params(),
                &before[..],
                "{threads} threads: an actor stepped"
            );
        }
        assert_eq!(m.updates, 0);
    }
}

/// On one thread, the update allocates only what matrixmultiply allocates inside each product
/// (its packing buffers, one allocation per `sgemm` call): counted here as the allocations of
/// the products alone, replayed through the same networks, against the whole update's.
#[test]
fn an_update_on_one_thread_allocates_only_inside_its_products() {
    let c = Config::default_scenario();
    let l = RowLayout::from_config(&c);
    let mut m = Maddpg::new(&c, l.clone(), &mut rng(4));
    assert_eq!(m.threads(), 1);
    let b = 128;
    let batch = random_batch(&l, &c, &mut rng(8), b, |row| row[0]);
    let mut priorities = Vec::new();
    m.update(&batch, &mut priorities).unwrap();
    let before = crate::allocations();
    m.update(&batch, &mut priorities).unwrap();
    let update = crate::allocations() - before;

    // One allocation per product: a forward pass is one product per layer.
    let mut cache = uavnes_shared::nn::Cache::default();
    let x = vec![0.1f32; b * m.critics[0].net.n_in()];
    m.critics[0].net.forward(&x, b, &mut cache);
    let before = crate::allocations();
    m.critics[0].net.forward(&x, b, &mut cache);
    let per_forward = crate::allocations() - before;
    let layers = m.critics[0].net.shape().n_layers();
    assert_eq!(
        per_forward, layers,
        "one allocation per product of a forward pass"
    );
    // The update's products (N = 3): target actors 3 × 3; per agent a target-critic forward
    // (3), the critic's forward (3) and backward (3 weight + 2 input products), the actor's
    // forward (3), the updated critic's forward (3) and input gradient (3), the actor's
    // backward (3 + 2).
    let n = l.dims.n_uavs;
    let products = 3 * n + n * (3 + 3 + 5 + 3 + 3 + 3 + 5);
    assert_eq!(
        update, products,
        "allocations of one update besides its products"
    );
}
