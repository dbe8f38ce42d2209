//! Checks of the MLP against an independent f64 implementation written from the documented
//! parameter layout, and of its bookkeeping (init, errors, caches, Polyak).

use super::*;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

fn rng(seed: u64) -> Xoshiro256PlusPlus {
    Xoshiro256PlusPlus::seed_from_u64(seed)
}

fn shape(sizes: &[usize], head: Head) -> MlpShape {
    MlpShape {
        sizes: sizes.to_vec(),
        head,
    }
}

fn uniform(r: &mut impl Rng, n: usize, a: f32) -> Vec<f32> {
    (0..n)
        .map(|_| (2.0 * r.random::<f32>() - 1.0) * a)
        .collect()
}

/// A network whose biases are not zero (so that ∂b is exercised with non-trivial activations)
/// and whose head sits in tanh's curved region.
fn random_net(s: &MlpShape, seed: u64) -> Mlp {
    let mut r = rng(seed);
    let params = uniform(&mut r, s.n_params(), 0.6);
    Mlp::from_params(s.clone(), params).unwrap()
}

/// The reference: f64, straight loops over the documented layout (per layer W n_out × n_in
/// row-major, then b), sharing no code with the implementation.
fn ref_forward(s: &MlpShape, params: &[f64], x: &[f64], batch: usize) -> Vec<f64> {
    let mut cur = x.to_vec();
    let mut off = 0;
    let n_layers = s.sizes.len() - 1;
    for l in 0..n_layers {
        let (ni, no) = (s.sizes[l], s.sizes[l + 1]);
        let w = &params[off..off + ni * no];
        let b = &params[off + ni * no..off + ni * no + no];
        off += ni * no + no;
        let mut next = vec![0.0; batch * no];
        for r in 0..batch {
            let mut zs = vec![0.0; no];
            for o in 0..no {
                zs[o] = b[o];
                for i in 0..ni {
                    zs[o] += w[o * ni + i] * cur[r * ni + i];
                }
            }
            for (o, &z) in zs.iter().enumerate() {
                next[r * no + o] = if l + 1 < n_layers {
                    z.max(0.0)
                } else {
                    match s.head {
                        Head::Tanh => z.tanh(),
                        Head::Linear => z,
                    }
                };
            }
        }
        cur = next;
    }
    assert_eq!(off, params.len());
    cur
}

fn to64(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| f64::from(x)).collect()
}

/// L = Σ c ⊙ y, so that ∂L/∂y = c: an arbitrary linear functional of the outputs, which checks
/// every output's gradient at once.
fn ref_loss(s: &MlpShape, p: &[f64], x: &[f64], batch: usize, c: &[f64]) -> f64 {
    ref_forward(s, p, x, batch)
        .iter()
        .zip(c)
        .map(|(y, c)| y * c)
        .sum()
}

/// Central differences in f64, step 1e-6: truncation error O(h²) ≈ 1e-12, round-off ≈ 1e-10;
/// both far below the f32 analytic gradient's own ≈1e-6 relative error.
fn finite_diff(f: impl Fn(&[f64]) -> f64, at: &[f64]) -> Vec<f64> {
    let h = 1e-6;
    let mut p = at.to_vec();
    (0..at.len())
        .map(|i| {
            let x0 = p[i];
            p[i] = x0 + h;
            let up = f(&p);
            p[i] = x0 - h;
            let down = f(&p);
            p[i] = x0;
            (up - down) / (2.0 * h)
        })
        .collect()
}

/// Worst violation of |g − fd| ≤ 2e-5 · max(|fd|, rms(fd)), as a ratio (≤ 1 passes).
///
/// The f32 analytic gradients land within ≈1e-6 relative of the f64 differences on these
/// shapes (worst ratio seen ≈ 0.03), so 2e-5 leaves a wide margin for other CPUs' rounding yet
/// catches a 0.01 % error (`gradient_check_detects_a_small_error`).
fn worst_ratio(got: &[f32], want: &[f64]) -> (f64, usize) {
    assert_eq!(got.len(), want.len());
    let rms = (want.iter().map(|x| x * x).sum::<f64>() / want.len() as f64)
        .sqrt()
        .max(1e-12);
    let mut worst = (0.0, 0);
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let r = (f64::from(g) - w).abs() / (2e-5 * w.abs().max(rms));
        if r > worst.0 {
            worst = (r, i);
        }
    }
    worst
}

struct Case {
    grad: Vec<f32>,
    d_input: Vec<f32>,
    fd_params: Vec<f64>,
    fd_input: Vec<f64>,
}

fn gradient_case(s: &MlpShape, batch: usize, seed: u64, kernel: Kernel) -> Case {
    let mut net = random_net(s, seed);
    net.set_kernel(kernel);
    let mut r = rng(seed ^ 0x9e37);
    let x = uniform(&mut r, batch * net.n_in(), 1.0);
    let c = uniform(&mut r, batch * net.n_out(), 1.0);

    let mut cache = Cache::new();
    net.forward(&x, batch, &mut cache);
    let mut grad = vec![0.0; net.n_params()];
    let mut d_input = vec![f32::NAN; x.len()];
    net.backward(&mut cache, &c, &mut grad, Some(&mut d_input));

    let (p64, x64, c64) = (to64(net.params()), to64(&x), to64(&c));
    let fd_params = finite_diff(|p| ref_loss(s, p, &x64, batch, &c64), &p64);
    let fd_input = finite_diff(|xx| ref_loss(s, &p64, xx, batch, &c64), &x64);
    Case {
        grad,
        d_input,
        fd_params,
        fd_input,
    }
}

const GRAD_SHAPES: &[(&[usize], usize)] = &[
    (&[3, 2], 1),          // one layer: the head only
    (&[3, 5, 4, 2], 1),    // batch 1
    (&[7, 6, 3], 4),       // batch > 1
    (&[10, 16, 16, 3], 5), // the actor's form
    (&[12, 9, 11, 1], 6),  // the critic's form (one output)
    (&[4, 20, 7], 9),      // a hidden layer above nalgebra's small-dimension threshold
];

/// Every weight and bias of every layer, and every input, for both heads, both kernels and
/// several shapes incl. batches > 1, against f64 finite differences of the f64 reference.
#[test]
fn backward_matches_finite_differences() {
    for kernel in Kernel::ALL {
        for head in [Head::Tanh, Head::Linear] {
            for (k, &(sizes, batch)) in GRAD_SHAPES.iter().enumerate() {
                let s = shape(sizes, head);
                let case = gradient_case(&s, batch, 100 + k as u64, kernel);
                // Per layer, W and b separately, so a failure names the block.
                let mut off = 0;
                for l in 0..s.n_layers() {
                    let (ni, no) = (sizes[l], sizes[l + 1]);
                    for (what, range) in [
                        ("W", off..off + ni * no),
                        ("b", off + ni * no..off + ni * no + no),
                    ] {
                        let (ratio, i) =
                            worst_ratio(&case.grad[range.clone()], &case.fd_params[range.clone()]);
                        assert!(
                            ratio <= 1.0,
                            "{kernel:?} {head:?} {sizes:?} batch {batch}: layer {l} {what}[{i}]: analytic {} vs fd {} ({ratio:.1}× tolerance)",
                            case.grad[range.start + i],
                            case.fd_params[range.start + i]
                        );
                    }
                    off += ni * no + no;
                }
                let (ratio, i) = worst_ratio(&case.d_input, &case.fd_input);
                assert!(
                    ratio <= 1.0,
                    "{kernel:?} {head:?} {sizes:?} batch {batch}: d_input[{i}]: {} vs {} ({ratio:.1}×)",
                    case.d_input[i],
                    case.fd_input[i]
                );
            }
        }
    }
}

/// The tolerance above is not vacuous: a 0.01 % error in the gradients is reported.
#[test]
fn gradient_check_detects_a_small_error() {
    let s = shape(&[10, 16, 16, 3], Head::Tanh);
    let case = gradient_case(&s, 5, 7, Kernel::DEFAULT);
    let scaled: Vec<f32> = case.grad.iter().map(|g| g * 1.0001).collect();
    assert!(worst_ratio(&scaled, &case.fd_params).0 > 1.0);
    let scaled: Vec<f32> = case.d_input.iter().map(|g| g * 1.0001).collect();
    assert!(worst_ratio(&scaled, &case.fd_input).0 > 1.0);
    // And the unscaled ones pass, with room.
    assert!(worst_ratio(&case.grad, &case.fd_params).0 < 0.5);
}

#[test]
fn forward_matches_reference() {
    for head in [Head::Tanh, Head::Linear] {
        let s = shape(&[10, 16, 16, 3], head);
        let net = random_net(&s, 3);
        let mut r = rng(4);
        let x = uniform(&mut r, 7 * 10, 1.0);
        let want = ref_forward(&s, &to64(net.params()), &to64(&x), 7);
        for kernel in Kernel::ALL {
            let mut net = net.clone();
            net.set_kernel(kernel);
            let got = net.forward(&x, 7, &mut Cache::new()).to_vec();
            for (g, w) in got.iter().zip(&want) {
                assert!(
                    (f64::from(*g) - w).abs() <= 1e-5 * (1.0 + w.abs()),
                    "{kernel:?} {head:?}: {g} vs {w}"
                );
            }
        }
    }
}

/// The actor's single-row path and the learner's batch path compute the same function.
#[test]
fn forward_one_equals_batch_row() {
    for (sizes, head) in [
        (&[45usize, 128, 128, 3][..], Head::Tanh),
        (&[30, 64, 1][..], Head::Linear),
        (&[5, 2][..], Head::Tanh),
    ] {
        let s = shape(sizes, head);
        let net = Mlp::new(s.clone(), &mut rng(11));
        let batch = 6;
        let x = uniform(&mut rng(12), batch * net.n_in(), 2.0);
        let mut cache = Cache::new();
        let ys = net.forward(&x, batch, &mut cache).to_vec();
        let mut scratch = Scratch::new(&s);
        let mut out = vec![0.0; net.n_out()];
        for r in 0..batch {
            net.forward_one(
                &x[r * net.n_in()..(r + 1) * net.n_in()],
                &mut scratch,
                &mut out,
            );
            for (o, (&a, &b)) in out.iter().zip(&ys[r * net.n_out()..]).enumerate() {
                assert!(
                    (a - b).abs() <= 2e-6 * (1.0 + b.abs()),
                    "{sizes:?} row {r} out {o}: {a} vs {b}"
                );
            }
        }
    }
}

/// A scratch made for a narrower network still works (it grows).
#[test]
fn forward_one_with_small_scratch_grows_it() {
    let s = shape(&[4, 32, 2], Head::Linear);
    let net = random_net(&s, 1);
    let x = [0.1, -0.2, 0.3, 0.4];
    let mut a = [0.0; 2];
    let mut b = [0.0; 2];
    net.forward_one(&x, &mut Scratch::new(&s), &mut a);
    net.forward_one(&x, &mut Scratch::new(&shape(&[4, 2], Head::Linear)), &mut b);
    assert_eq!(a, b);
}

#[test]
fn backward_accumulates_into_grad() {
    let s = shape(&[6, 8, 3], Head::Tanh);
    let net = random_net(&s, 5);
    let x = uniform(&mut rng(6), 4 * 6, 1.0);
    let d = uniform(&mut rng(7), 4 * 3, 1.0);
    let mut cache = Cache::new();
    net.forward(&x, 4, &mut cache);
    let mut once = vec![0.0; net.n_params()];
    net.backward(&mut cache, &d, &mut once, None);
    let mut twice = vec![0.0; net.n_params()];
    net.backward(&mut cache, &d, &mut twice, None);
    net.backward(&mut cache, &d, &mut twice, None);
    for (a, b) in once.iter().zip(&twice) {
        assert!((2.0 * a - b).abs() <= 1e-6 * (1.0 + b.abs()), "{a} {b}");
    }
}

/// The actor-update path gives the same columns as the full backward and no parameter gradient.
#[test]
fn backward_input_is_a_column_block_of_d_input() {
    let s = shape(&[9, 12, 12, 1], Head::Linear);
    let net = random_net(&s, 8);
    let batch = 5;
    let x = uniform(&mut rng(9), batch * 9, 1.0);
    let d = uniform(&mut rng(10), batch, 1.0);
    let mut cache = Cache::new();
    net.forward(&x, batch, &mut cache);
    let mut grad = vec![0.0; net.n_params()];
    let mut full = vec![0.0; batch * 9];
    net.backward(&mut cache, &d, &mut grad, Some(&mut full));
    for cols in [6..9, 0..1, 2..7, 4..4] {
        let mut part = vec![f32::NAN; batch * cols.len()];
        net.backward_input(&mut cache, &d, cols.clone(), &mut part);
        for r in 0..batch {
            for (j, c) in cols.clone().enumerate() {
                let (a, b) = (part[r * cols.len() + j], full[r * 9 + c]);
                assert!(
                    (a - b).abs() <= 1e-6 * (1.0 + b.abs()),
                    "cols {cols:?} ({r},{c}): {a} vs {b}"
                );
            }
        }
    }
}

#[test]
#[should_panic(expected = "outside")]
fn backward_input_refuses_columns_past_n_in() {
    let s = shape(&[3, 2], Head::Linear);
    let net = random_net(&s, 1);
    let mut cache = Cache::new();
    net.forward(&[0.0; 3], 1, &mut cache);
    net.backward_input(&mut cache, &[1.0], 2..4, &mut [0.0; 2]);
}

#[test]
#[should_panic(expected = "holds no forward")]
fn backward_without_forward_panics() {
    let s = shape(&[3, 2], Head::Linear);
    let net = random_net(&s, 1);
    net.backward(&mut Cache::new(), &[], &mut vec![0.0; s.n_params()], None);
}

#[test]
#[should_panic(expected = "holds no forward")]
fn backward_after_forward_of_another_shape_panics() {
    let a = random_net(&shape(&[3, 4, 2], Head::Linear), 1);
    let b = random_net(&shape(&[3, 5, 2], Head::Linear), 1);
    let mut cache = Cache::new();
    a.forward(&[0.0; 3], 1, &mut cache);
    b.backward(&mut cache, &[0.0; 2], &mut vec![0.0; b.n_params()], None);
}

/// Once warmed up at a batch size, neither forward nor backward touches the allocator: every
/// buffer keeps its address and capacity (also when the batch then shrinks and comes back).
#[test]
fn cache_does_not_reallocate_once_warm() {
    let s = shape(&[20, 32, 16, 3], Head::Tanh);
    let net = random_net(&s, 2);
    let x = uniform(&mut rng(3), 64 * 20, 1.0);
    let d = uniform(&mut rng(4), 64 * 3, 1.0);
    let mut grad = vec![0.0; net.n_params()];
    let mut dx = vec![0.0; 64 * 20];
    let mut cache = Cache::new();
    net.forward(&x, 64, &mut cache);
    net.backward(&mut cache, &d, &mut grad, Some(&mut dx));
    let warm = cache.buffers();
    for batch in [64, 10, 64, 1, 64] {
        net.forward(&x[..batch * 20], batch, &mut cache);
        net.backward(
            &mut cache,
            &d[..batch * 3],
            &mut grad,
            Some(&mut dx[..batch * 20]),
        );
        assert_eq!(cache.buffers(), warm, "batch {batch}");
    }
}

#[test]
fn from_params_checks_length_and_shape() {
    let s = shape(&[3, 4, 2], Head::Linear);
    assert_eq!(s.n_params(), 3 * 4 + 4 + 4 * 2 + 2);
    assert_eq!(
        Mlp::from_params(s.clone(), vec![0.0; 25]).unwrap_err(),
        NnError::ParamCount {
            sizes: vec![3, 4, 2],
            expected: 26,
            got: 25
        }
    );
    assert!(matches!(
        Mlp::from_params(s.clone(), vec![0.0; 27]),
        Err(NnError::ParamCount { got: 27, .. })
    ));
    let p: Vec<f32> = (0..26).map(|i| i as f32).collect();
    let net = Mlp::from_params(s, p.clone()).unwrap();
    assert_eq!(net.params(), &p[..]);
    assert_eq!((net.n_in(), net.n_out(), net.n_params()), (3, 2, 26));
    // layer() follows the documented layout.
    let (w1, b1) = net.layer(1);
    assert_eq!(w1, &p[16..24]);
    assert_eq!(b1, &p[24..26]);
    for bad in [vec![], vec![3], vec![3, 0, 2]] {
        assert_eq!(
            Mlp::from_params(shape(&bad, Head::Tanh), vec![]).unwrap_err(),
            NnError::Shape { sizes: bad.clone() }
        );
    }
}

#[test]
#[should_panic(expected = "Mlp::new")]
fn new_refuses_a_bad_shape() {
    let _ = Mlp::new(shape(&[4], Head::Tanh), &mut rng(0));
}

/// The documented scheme, re-derived: one u per weight, layer by layer, (2u − 1)·bound with
/// the He bound √(6/n_in) on hidden layers and the Glorot bound √(6/(n_in + n_out)) (or the
/// given uniform a) on the head; biases 0. Same seed ⇒ same bits; other seed ⇒ other weights.
#[test]
fn init_is_deterministic_and_follows_the_documented_scheme() {
    let sizes = [45, 128, 128, 3];
    for (init, head_bound) in [
        (HeadInit::Xavier, (6.0f64 / 131.0).sqrt() as f32),
        (HeadInit::Uniform(3e-3), 3e-3),
    ] {
        let s = shape(&sizes, Head::Tanh);
        let a = Mlp::with_head_init(s.clone(), init, &mut rng(42));
        let b = Mlp::with_head_init(s.clone(), init, &mut rng(42));
        let c = Mlp::with_head_init(s.clone(), init, &mut rng(43));
        assert!(
            a.params()
                .iter()
                .zip(b.params())
                .all(|(x, y)| x.to_bits() == y.to_bits())
        );
        assert_ne!(a.params(), c.params());

        let mut r = rng(42);
        for (l, &fan_in) in sizes[..3].iter().enumerate() {
            let (w, bias) = a.layer(l);
            let bound = if l < 2 {
                (6.0f64 / fan_in as f64).sqrt() as f32
            } else {
                head_bound
            };
            for &x in w {
                let u: f32 = r.random();
                assert_eq!(x.to_bits(), ((2.0 * u - 1.0) * bound).to_bits());
            }
            assert!(bias.iter().all(|&x| x == 0.0));
        }
    }
    assert_eq!(
        Mlp::new(shape(&sizes, Head::Tanh), &mut rng(42)).params(),
        Mlp::with_head_init(shape(&sizes, Head::Tanh), HeadInit::Xavier, &mut rng(42)).params()
    );
}

/// He's point: the variance of a hidden layer's weights is 2 / n_in (checked on the critic's
/// first layer, 163 584 weights, so the sample variance is within ≈0.5 %).
#[test]
fn he_init_has_variance_two_over_fan_in() {
    let net = Mlp::new(shape(&[639, 256, 256, 1], Head::Linear), &mut rng(1));
    let (w, _) = net.layer(0);
    let var = w.iter().map(|&x| f64::from(x).powi(2)).sum::<f64>() / w.len() as f64;
    let want = 2.0 / 639.0;
    assert!((var / want - 1.0).abs() < 0.02, "{var} vs {want}");
}

#[test]
fn polyak_mixes_elementwise() {
    let mut t = [1.0f32, 2.0, -4.0];
    polyak(&mut t, &[3.0, 0.0, 4.0], 0.25);
    assert_eq!(t, [1.5, 1.5, -2.0]); // 0.25·3 + 0.75·1, 0.25·0 + 0.75·2, 0.25·4 − 0.75·4
    polyak(&mut t, &[9.0, 9.0, 9.0], 0.0);
    assert_eq!(t, [1.5, 1.5, -2.0]);
    let online = [0.1f32, -7.3, 1e-30];
    polyak(&mut t, &online, 1.0);
    assert_eq!(t, online);
    // τ = 0.01 from 0 towards 1, n times: 1 − 0.99ⁿ.
    let mut t = [0.0f32];
    for _ in 0..100 {
        polyak(&mut t, &[1.0], 0.01);
    }
    assert!(
        (f64::from(t[0]) - (1.0 - 0.99f64.powi(100))).abs() < 1e-5,
        "{}",
        t[0]
    );
}

#[test]
#[should_panic(expected = "differ in length")]
fn polyak_refuses_mismatched_lengths() {
    polyak(&mut [0.0; 3], &[0.0; 2], 0.5);
}

#[test]
fn relu_keeps_nan() {
    let s = shape(&[1, 1, 1], Head::Linear);
    let net = Mlp::from_params(s.clone(), vec![1.0, 0.0, 1.0, 0.0]).unwrap();
    let mut out = [0.0];
    net.forward_one(&[f32::NAN], &mut Scratch::new(&s), &mut out);
    assert!(out[0].is_nan());
    assert!(net.forward(&[f32::NAN], 1, &mut Cache::new())[0].is_nan());
}
