//! One MADDPG update (N = 3, default network sizes) at batch 128 (the default), 256 and 1024,
//! for both critic inputs, on 1 and 2 update threads (`Maddpg::set_threads`: agents' steps in
//! parallel), with the achieved GEMM GFLOP/s printed (forward and backward products counted).
//! Each GEMM runs on one thread: the bench pins `MATMUL_NUM_THREADS=1` (matrixmultiply's own
//! threading waits by yielding, so its figures would move with the machine's load). (The lab's
//! afterstate critics were timed by this bench at 411f98d.)

use criterion::{Criterion, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use std::hint::black_box;
use uavnes_learner::maddpg::Maddpg;
use uavnes_learner::replay::SampleBatch;
use uavnes_shared::RowLayout;
use uavnes_shared::config::ConfigBuilder;
use uavnes_shared::dims::ACTION_DIM;

/// GEMM FLOPs of one forward pass, 2·B·Σ in·out.
fn fwd(sizes: &[usize], b: usize) -> f64 {
    sizes
        .windows(2)
        .map(|w| 2.0 * (b * w[0] * w[1]) as f64)
        .sum()
}

/// Backward: ∂W of every layer plus ∂x of every layer but the first (twice the forward, less
/// the first layer's input gradient).
fn bwd(sizes: &[usize], b: usize) -> f64 {
    2.0 * fwd(sizes, b) - 2.0 * (b * sizes[0] * sizes[1]) as f64
}

/// `input_grad_cols`: the critic input columns whose gradient the actor step needs (a_i's 3
/// for the plain critic input).
fn update_flops(
    actor: &[usize],
    critic: &[usize],
    n: usize,
    b: usize,
    input_grad_cols: usize,
) -> f64 {
    let target_actors = n as f64 * fwd(actor, b);
    let critic_step = 2.0 * fwd(critic, b) + bwd(critic, b);
    // ∂Q/∂a_i: ∂x of every critic layer but the first, whose ∂x is `input_grad_cols` only.
    let critic_input_grad = fwd(critic, b) - 2.0 * (b * critic[0] * critic[1]) as f64
        + 2.0 * (b * input_grad_cols * critic[1]) as f64;
    let actor_step = fwd(actor, b) + fwd(critic, b) + critic_input_grad + bwd(actor, b);
    target_actors + n as f64 * (critic_step + actor_step)
}

fn bench(c: &mut Criterion) {
    // SAFETY: no other thread exists yet: criterion runs the benches on this one.
    let gemm = unsafe { uavnes_shared::nn::gemm::cap_threads_unless_chosen(1) };
    eprintln!("GEMM threads per product: {gemm} (MATMUL_NUM_THREADS)");
    for critic_input in ["global_state", "joint_observations"] {
        for (b, threads) in [128usize, 256, 1024]
            .into_iter()
            .flat_map(|b| [(b, 1usize), (b, 2)])
        {
            let cfg = ConfigBuilder::new()
                .set(&format!("maddpg.batch_size={b}"))
                .set(&format!("maddpg.critic_input={critic_input}"))
                .set("rate_limiter.min_size_to_sample=2048")
                .build()
                .unwrap();
            let layout = RowLayout::from_config(&cfg);
            let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(1);
            let mut m = Maddpg::new(&cfg, layout.clone(), &mut rng);
            m.set_threads(threads);
            let mut rows: Vec<f32> = (0..b * layout.len)
                .map(|_| rng.random::<f32>() * 2.0 - 1.0)
                .collect();
            for row in rows.chunks_exact_mut(layout.len) {
                row[layout.discount] = cfg.maddpg.gamma as f32;
            }
            let batch = SampleBatch {
                rows,
                weights: vec![1.0; b],
                indices: vec![0; b],
                keys: vec![0; b],
                probabilities: vec![1.0 / b as f64; b],
            };
            let mut pr = Vec::new();
            let a = m.actors[0].net.shape().sizes.clone();
            let q = m.critics[0].net.shape().sizes.clone();
            let flops = update_flops(&a, &q, layout.dims.n_uavs, b, ACTION_DIM);
            let name = format!("maddpg_update/{critic_input}/batch_{b}/threads_{threads}");
            let mut elapsed = std::time::Duration::ZERO;
            let mut iters = 0u64;
            c.bench_function(&name, |bch| {
                bch.iter_custom(|n| {
                    let t = std::time::Instant::now();
                    for _ in 0..n {
                        black_box(m.update(&batch, &mut pr).unwrap());
                    }
                    let e = t.elapsed();
                    elapsed += e;
                    iters += n;
                    e
                })
            });
            if iters == 0 {
                continue; // filtered out by the bench's name pattern
            }
            let per = elapsed.as_secs_f64() / iters as f64;
            eprintln!(
                "{name}: {:.2} ms/update, {:.2} GFLOP/update, {:.1} GFLOP/s",
                per * 1e3,
                flops / 1e9,
                flops / per / 1e9
            );
        }
    }
}

criterion_group! {
    name = maddpg;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(maddpg);
