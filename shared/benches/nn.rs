//! The MLP's cost at the MADDPG shapes: the critic (joint observation + joint action = 639
//! inputs, 256 → 256 → 1) and the actor (45 → 128 → 128 → 3), at batches 256 and 1024.
//!
//! Groups:
//! - `gemm`: the critic's individual products with both kernels, throughput in FLOP/s
//!   (criterion's "elem/s" is FLOP/s here);
//! - `mlp`: forward and forward + backward of both networks with both kernels, and the critic's
//!   forward + `backward_input` (the actor update's path);
//! - `forward_one`: the actor's single-row path.
//!
//! After the groups, a plain timing loop prints (stderr) the critic forward + backward GFLOP/s,
//! counting GEMM FLOPs only: forward 2·b·in·out per layer; backward 2·b·in·out for ∂W of every
//! layer plus 2·b·in·out for ∂x of every layer but the first (the critic update needs no ∂x).
//!
//! Run: `cargo bench -p uavnes-shared --bench nn -- --warm-up-time 1 --measurement-time 3`.

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use uavnes_shared::nn::gemm::{self, Kernel, MatMut, MatRef};
use uavnes_shared::nn::{Cache, Head, Mlp, MlpShape, Scratch};

const CRITIC: &[usize] = &[639, 256, 256, 1];
const ACTOR: &[usize] = &[45, 128, 128, 3];
const BATCHES: [usize; 2] = [256, 1024];

fn random(n: usize, seed: u64) -> Vec<f32> {
    let mut r = Xoshiro256PlusPlus::seed_from_u64(seed);
    (0..n).map(|_| 2.0 * r.random::<f32>() - 1.0).collect()
}

fn net(sizes: &[usize], head: Head, kernel: Kernel) -> Mlp {
    let mut n = Mlp::new(
        MlpShape {
            sizes: sizes.to_vec(),
            head,
        },
        &mut Xoshiro256PlusPlus::seed_from_u64(1),
    );
    n.set_kernel(kernel);
    n
}

/// GEMM FLOPs of a forward (Σ 2·b·in·out).
fn forward_flops(sizes: &[usize], batch: usize) -> u64 {
    sizes
        .windows(2)
        .map(|w| 2 * (batch * w[0] * w[1]) as u64)
        .sum()
}

/// GEMM FLOPs of a backward without ∂x: ∂W everywhere, ∂a for every layer above the first.
fn backward_flops(sizes: &[usize], batch: usize) -> u64 {
    let per_layer: Vec<u64> = sizes
        .windows(2)
        .map(|w| 2 * (batch * w[0] * w[1]) as u64)
        .collect();
    per_layer.iter().sum::<u64>() + per_layer[1..].iter().sum::<u64>()
}

fn bench_gemm(c: &mut Criterion) {
    let mut g = c.benchmark_group("gemm");
    let (n_in, h) = (CRITIC[0], CRITIC[1]);
    for batch in BATCHES {
        let x = random(batch * n_in, 2);
        let hid = random(batch * h, 3);
        let w1 = random(h * n_in, 4);
        let w2 = random(h * h, 5);
        let w3 = random(h, 6);
        let delta = random(batch * h, 7);
        let mut out = vec![0.0f32; batch * n_in.max(h)];
        let mut gw = vec![0.0f32; h * n_in];
        for kernel in Kernel::ALL {
            let k = format!("{kernel:?}");
            // Forward, layer 1: (b × 639)·(256 × 639)ᵀ.
            g.throughput(Throughput::Elements((2 * batch * n_in * h) as u64));
            g.bench_function(
                BenchmarkId::new(format!("fwd_l1_{batch}x{n_in}x{h}"), &k),
                |bch| {
                    bch.iter(|| {
                        gemm::gemm(
                            kernel,
                            1.0,
                            MatRef::row_major(black_box(&x), batch, n_in),
                            MatRef::row_major(&w1, h, n_in).t(),
                            0.0,
                            MatMut::row_major(&mut out[..batch * h], batch, h),
                        )
                    })
                },
            );
            // Forward, layer 2: (b × 256)·(256 × 256)ᵀ.
            g.throughput(Throughput::Elements((2 * batch * h * h) as u64));
            g.bench_function(
                BenchmarkId::new(format!("fwd_l2_{batch}x{h}x{h}"), &k),
                |bch| {
                    bch.iter(|| {
                        gemm::gemm(
                            kernel,
                            1.0,
                            MatRef::row_major(black_box(&hid), batch, h),
                            MatRef::row_major(&w2, h, h).t(),
                            0.0,
                            MatMut::row_major(&mut out[..batch * h], batch, h),
                        )
                    })
                },
            );
            // Forward, head: (b × 256)·(1 × 256)ᵀ.
            g.throughput(Throughput::Elements((2 * batch * h) as u64));
            g.bench_function(
                BenchmarkId::new(format!("fwd_l3_{batch}x{h}x1"), &k),
                |bch| {
                    bch.iter(|| {
                        gemm::gemm(
                            kernel,
                            1.0,
                            MatRef::row_major(black_box(&hid), batch, h),
                            MatRef::row_major(&w3, 1, h).t(),
                            0.0,
                            MatMut::row_major(&mut out[..batch], batch, 1),
                        )
                    })
                },
            );
            // Backward ∂W, layer 1: (b × 256)ᵀ·(b × 639), accumulated.
            g.throughput(Throughput::Elements((2 * batch * n_in * h) as u64));
            g.bench_function(
                BenchmarkId::new(format!("dw_l1_{h}x{batch}x{n_in}"), &k),
                |bch| {
                    bch.iter(|| {
                        gemm::gemm(
                            kernel,
                            1.0,
                            MatRef::row_major(black_box(&delta), batch, h).t(),
                            MatRef::row_major(&x, batch, n_in),
                            1.0,
                            MatMut::row_major(&mut gw, h, n_in),
                        )
                    })
                },
            );
            // Backward ∂a, layer 2: (b × 256)·(256 × 256).
            g.throughput(Throughput::Elements((2 * batch * h * h) as u64));
            g.bench_function(
                BenchmarkId::new(format!("dx_l2_{batch}x{h}x{h}"), &k),
                |bch| {
                    bch.iter(|| {
                        gemm::gemm(
                            kernel,
                            1.0,
                            MatRef::row_major(black_box(&delta), batch, h),
                            MatRef::row_major(&w2, h, h),
                            0.0,
                            MatMut::row_major(&mut out[..batch * h], batch, h),
                        )
                    })
                },
            );
        }
    }
    g.finish();
}

fn bench_mlp(c: &mut Criterion) {
    let mut g = c.benchmark_group("mlp");
    for (name, sizes, head) in [
        ("critic", CRITIC, Head::Linear),
        ("actor", ACTOR, Head::Tanh),
    ] {
        for batch in BATCHES {
            let x = random(batch * sizes[0], 8);
            let d_out = random(batch * sizes[sizes.len() - 1], 9);
            for kernel in Kernel::ALL {
                let n = net(sizes, head, kernel);
                let mut cache = Cache::new();
                let mut grad = vec![0.0f32; n.n_params()];
                let id = format!("{kernel:?}/b{batch}");
                g.throughput(Throughput::Elements(forward_flops(sizes, batch)));
                g.bench_function(BenchmarkId::new(format!("{name}_forward"), &id), |bch| {
                    bch.iter(|| {
                        black_box(n.forward(black_box(&x), batch, &mut cache));
                    })
                });
                g.throughput(Throughput::Elements(
                    forward_flops(sizes, batch) + backward_flops(sizes, batch),
                ));
                g.bench_function(BenchmarkId::new(format!("{name}_fwd_bwd"), &id), |bch| {
                    bch.iter(|| {
                        n.forward(black_box(&x), batch, &mut cache);
                        n.backward(&mut cache, &d_out, &mut grad, None);
                        black_box(&grad);
                    })
                });
            }
            if name == "critic" {
                // The actor update: Q(s, a) forward, then ∂Q/∂a_i for one agent's 3 action columns.
                let n = net(sizes, head, Kernel::DEFAULT);
                let mut cache = Cache::new();
                let mut da = vec![0.0f32; batch * 3];
                // Forward, the δ's of the layers above the first, and 3 columns of the first.
                let w: Vec<u64> = sizes
                    .windows(2)
                    .map(|w| 2 * (batch * w[0] * w[1]) as u64)
                    .collect();
                let d_input_flops = w[1..].iter().sum::<u64>() + 2 * (batch * sizes[1] * 3) as u64;
                g.throughput(Throughput::Elements(
                    forward_flops(sizes, batch) + d_input_flops,
                ));
                g.bench_function(
                    BenchmarkId::new("critic_fwd_dQda", format!("b{batch}")),
                    |bch| {
                        bch.iter(|| {
                            n.forward(black_box(&x), batch, &mut cache);
                            n.backward_input(&mut cache, &d_out, 636..639, &mut da);
                            black_box(&da);
                        })
                    },
                );
            }
        }
    }
    g.finish();
}

fn bench_forward_one(c: &mut Criterion) {
    let n = net(ACTOR, Head::Tanh, Kernel::DEFAULT);
    let x = random(ACTOR[0], 10);
    let mut scratch = Scratch::new(n.shape());
    let mut out = [0.0f32; 3];
    c.bench_function("forward_one/actor_45x128x128x3", |bch| {
        bch.iter(|| {
            n.forward_one(black_box(&x), &mut scratch, &mut out);
            black_box(&out);
        })
    });
}

/// The critic forward + backward GFLOP/s the lead reports, timed directly (criterion's own
/// numbers are not readable from here). The two kernels alternate iteration by iteration so
/// that a load change on a shared machine hits both alike; the median and the best iteration
/// are printed (the best is the closest to an unloaded machine).
fn report_critic_gflops(_c: &mut Criterion) {
    for batch in BATCHES {
        let x = random(batch * CRITIC[0], 11);
        let d_out = random(batch, 12);
        let flops = (forward_flops(CRITIC, batch) + backward_flops(CRITIC, batch)) as f64;
        let mut runs: Vec<_> = Kernel::ALL
            .iter()
            .map(|&k| {
                let n = net(CRITIC, Head::Linear, k);
                let grad = vec![0.0f32; n.n_params()];
                (k, n, Cache::new(), grad, Vec::new())
            })
            .collect();
        let start = Instant::now();
        let mut round = 0;
        while start.elapsed() < Duration::from_secs(4) {
            for (_, n, cache, grad, times) in &mut runs {
                let t = Instant::now();
                n.forward(&x, batch, cache);
                n.backward(cache, &d_out, grad, None);
                // The first rounds warm the caches and the thread pool.
                if round >= 3 {
                    times.push(t.elapsed().as_secs_f64());
                }
            }
            round += 1;
        }
        for (k, _, _, _, times) in &mut runs {
            times.sort_by(f64::total_cmp);
            let (median, best) = (times[times.len() / 2], times[0]);
            eprintln!(
                "critic {CRITIC:?} forward+backward, batch {batch}, {k:?}: {:.1} MFLOP; \
                 median {:.3} ms = {:.1} GFLOP/s, best {:.3} ms = {:.1} GFLOP/s ({} iterations)",
                flops / 1e6,
                median * 1e3,
                flops / median / 1e9,
                best * 1e3,
                flops / best / 1e9,
                times.len()
            );
        }
    }
}

criterion_group!(
    benches,
    bench_gemm,
    bench_mlp,
    bench_forward_one,
    report_critic_gflops
);
criterion_main!(benches);
