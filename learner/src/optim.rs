//! Adam with gradient-norm clipping, and the learning-rate drop.
//!
//! The paper trains actors and critics with Adam and clips gradient norms "to prevent
//! instability" (§ Network Architecture); its learning rate drops at episode 5 000 of 25 000
//! (the step in its training-reward curve), which is [`lr_at`]. Everything works on the flat
//! parameter vectors of `uavnes_shared::nn::Mlp`.

/// β1, the decay of the first-moment (mean) estimate (Kingma & Ba 2015's default).
pub const ADAM_BETA1: f32 = 0.9;
/// β2, the decay of the second-moment (uncentred variance) estimate.
pub const ADAM_BETA2: f32 = 0.999;
/// ε, added to √v̂ so that a parameter whose gradient has always been 0 gets a zero step, not
/// 0/0.
pub const ADAM_EPS: f32 = 1e-8;

/// Adam (Kingma & Ba 2015, Algorithm 1) over one flat parameter vector.
///
/// The state (t, m, v) is exposed through [`Adam::step_count`] / [`Adam::moments`] and restored
/// by [`Adam::from_state`], so that a resumed run continues with the same bias corrections and
/// moment estimates instead of re-warming (a fresh Adam's first steps are ≈ lr·sign(g), much
/// larger than a converged one's).
#[derive(Debug, Clone, PartialEq)]
pub struct Adam {
    lr: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
    /// Steps taken; the next step is number t + 1.
    t: u64,
    m: Vec<f32>,
    v: Vec<f32>,
}

impl Adam {
    pub fn new(n_params: usize, lr: f32) -> Adam {
        Adam::from_state(lr, 0, vec![0.0; n_params], vec![0.0; n_params])
    }

    /// A checkpointed optimiser: `t` steps taken, moments `m` and `v`.
    ///
    /// # Panics
    /// If `m` and `v` differ in length (the caller checks a checkpoint against the network
    /// before restoring it).
    pub fn from_state(lr: f32, t: u64, m: Vec<f32>, v: Vec<f32>) -> Adam {
        assert_eq!(
            m.len(),
            v.len(),
            "Adam::from_state: m and v differ in length"
        );
        Adam {
            lr,
            beta1: ADAM_BETA1,
            beta2: ADAM_BETA2,
            eps: ADAM_EPS,
            t,
            m,
            v,
        }
    }

    /// For schedules ([`lr_at`]); the moments are kept, as is usual for a decayed Adam.
    /// Becomes a copy of `other`, reusing this one's buffers (a per-update snapshot).
    pub fn copy_from(&mut self, other: &Adam) {
        self.lr = other.lr;
        self.beta1 = other.beta1;
        self.beta2 = other.beta2;
        self.eps = other.eps;
        self.t = other.t;
        self.m.clone_from(&other.m);
        self.v.clone_from(&other.v);
    }

    pub fn set_lr(&mut self, lr: f32) {
        self.lr = lr;
    }

    pub fn lr(&self) -> f32 {
        self.lr
    }

    pub fn step_count(&self) -> u64 {
        self.t
    }

    /// (m, v): the first and second moment estimates, before bias correction.
    pub fn moments(&self) -> (&[f32], &[f32]) {
        (&self.m, &self.v)
    }

    pub fn n_params(&self) -> usize {
        self.m.len()
    }

    /// One update θ ← θ − lr · m̂ / (√v̂ + ε), with
    /// m ← β1·m + (1 − β1)·g, v ← β2·v + (1 − β2)·g², m̂ = m / (1 − β1ᵗ), v̂ = v / (1 − β2ᵗ).
    ///
    /// The bias corrections undo the zero initialisation of m and v, which would otherwise make
    /// the first steps tiny (m ≈ 0.1·g at t = 1). They are computed in f64 because 1 − β2ᵗ is
    /// ≈ 1e-3 at t = 1 and f32 would lose digits of it.
    ///
    /// # Panics
    /// If `params` or `grad` does not have the optimiser's length.
    pub fn step(&mut self, params: &mut [f32], grad: &[f32]) {
        assert_eq!(params.len(), self.m.len(), "Adam::step: params length");
        assert_eq!(grad.len(), self.m.len(), "Adam::step: grad length");
        self.t += 1;
        // β^t → 0 long before t leaves i32 (0.999^30000 < 1e-13), so the clamp changes nothing.
        let t = i32::try_from(self.t).unwrap_or(i32::MAX);
        let inv_bc1 = (1.0 / (1.0 - f64::from(self.beta1).powi(t))) as f32;
        let inv_bc2 = (1.0 / (1.0 - f64::from(self.beta2).powi(t))) as f32;
        let (b1, b2, lr, eps) = (self.beta1, self.beta2, self.lr, self.eps);
        for (((p, &g), m), v) in params
            .iter_mut()
            .zip(grad)
            .zip(&mut self.m)
            .zip(&mut self.v)
        {
            *m = b1 * *m + (1.0 - b1) * g;
            *v = b2 * *v + (1.0 - b2) * g * g;
            let m_hat = *m * inv_bc1;
            let v_hat = *v * inv_bc2;
            *p -= lr * m_hat / (v_hat.sqrt() + eps);
        }
    }
}

/// Scales `grad` in place so that its L2 norm is at most `max_norm` (Pascanu et al. 2013:
/// rescaling keeps the direction, unlike clipping each component); returns the norm before
/// clipping, for logging.
///
/// A non-finite norm (a NaN or ∞ in the gradient) is returned and the gradient left as it is:
/// scaling would turn ∞ into NaN and hide the cause, and the caller should skip that step.
///
/// The sum of squares is accumulated in f64 (in eight lanes so that it vectorises): a critic has
/// ~2·10⁵ parameters, enough for a serial f32 sum to lose its low digits.
pub fn clip_grad_norm(grad: &mut [f32], max_norm: f32) -> f32 {
    const L: usize = 8;
    let chunks = grad.chunks_exact(L);
    let tail: f64 = chunks
        .remainder()
        .iter()
        .map(|&g| f64::from(g) * f64::from(g))
        .sum();
    let mut acc = [0.0f64; L];
    for c in chunks {
        for i in 0..L {
            acc[i] += f64::from(c[i]) * f64::from(c[i]);
        }
    }
    let norm = (acc.iter().sum::<f64>() + tail).sqrt();
    if norm.is_finite() && norm > f64::from(max_norm) {
        let scale = (f64::from(max_norm) / norm) as f32;
        grad.iter_mut().for_each(|g| *g *= scale);
    }
    norm as f32
}

/// The learning rate at `episode`: `base_lr` before `decay_episode`, `base_lr · factor` from it
/// on (the paper's drop at 5 000 of 25 000 episodes).
pub fn lr_at(base_lr: f64, decay_episode: u64, factor: f64, episode: u64) -> f64 {
    if episode >= decay_episode {
        base_lr * factor
    } else {
        base_lr
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f32, b: f64, tol: f64) -> bool {
        (f64::from(a) - b).abs() <= tol
    }

    /// Within `rel` of the exact decimal value. The f32 β's are not the decimals: 1 − 0.9f32 is
    /// 2.4e-7 (relative) off 0.1 and 1 − 0.999f32 is 1.3e-5 off 0.001, hence 1e-6 for m and
    /// 2e-5 for v. The bias corrections use the same f32 β's, so θ is not affected.
    fn close_rel(a: f32, b: f64, rel: f64) -> bool {
        (f64::from(a) - b).abs() <= rel * b.abs()
    }

    /// Two steps worked by hand, lr = 0.01, θ₀ = (1, −2, 0.5), g₁ = (0.5, −1, 0), g₂ = (0.1, 0.2, −0.3).
    #[test]
    fn adam_matches_two_hand_computed_steps() {
        let mut adam = Adam::new(3, 0.01);
        let mut p = [1.0f32, -2.0, 0.5];

        // t = 1: m = 0.1·g = (0.05, −0.1, 0); v = 0.001·g² = (0.00025, 0.001, 0);
        // m̂ = m/0.1 = g; v̂ = v/0.001 = g²; step = 0.01·g/(|g| + 1e-8) ≈ 0.01·sign(g), and 0
        // for the zero gradient (0 / (0 + ε)).
        adam.step(&mut p, &[0.5, -1.0, 0.0]);
        assert_eq!(adam.step_count(), 1);
        let (m, v) = adam.moments();
        for (got, want) in m.iter().zip([0.05, -0.1, 0.0]) {
            assert!(close_rel(*got, want, 1e-6), "m {got} vs {want}");
        }
        for (got, want) in v.iter().zip([0.00025, 0.001, 0.0]) {
            assert!(close_rel(*got, want, 2e-5), "v {got} vs {want}");
        }
        for (got, want) in p.iter().zip([0.99, -1.99, 0.5]) {
            assert!(close(*got, want, 1e-6), "θ₁ {got} vs {want}");
        }

        // t = 2: m = 0.9·m + 0.1·g₂ = (0.055, −0.07, −0.03);
        // v = 0.999·v + 0.001·g₂² = (0.00025975, 0.001039, 0.00009);
        // 1 − 0.9² = 0.19, 1 − 0.999² = 0.001999;
        // m̂ = (0.2894737, −0.3684211, −0.1578947); v̂ = (0.1299400, 0.5197599, 0.0450225);
        // √v̂ = (0.3604719, 0.7209437, 0.2121851);
        // θ₂ = θ₁ − 0.01·m̂/√v̂ = (0.99 − 0.0080304, −1.99 + 0.0051103, 0.5 + 0.0074414).
        adam.step(&mut p, &[0.1, 0.2, -0.3]);
        assert_eq!(adam.step_count(), 2);
        let (m, v) = adam.moments();
        for (got, want) in m.iter().zip([0.055, -0.07, -0.03]) {
            assert!(close_rel(*got, want, 1e-6), "m {got} vs {want}");
        }
        for (got, want) in v.iter().zip([0.00025975, 0.001039, 0.00009]) {
            assert!(close_rel(*got, want, 2e-5), "v {got} vs {want}");
        }
        for (got, want) in p.iter().zip([0.9819696, -1.9848897, 0.5074414]) {
            assert!(close(*got, want, 1e-6), "θ₂ {got} vs {want}");
        }
    }

    /// A restored optimiser continues exactly as the original would have.
    #[test]
    fn adam_state_round_trips() {
        let mut a = Adam::new(4, 3e-4);
        let mut pa = [0.3f32, -0.1, 2.0, 0.0];
        for k in 0..5 {
            let g = [0.1 * k as f32, -0.2, 0.05, 1.0];
            a.step(&mut pa, &g);
        }
        let (m, v) = a.moments();
        let mut b = Adam::from_state(a.lr(), a.step_count(), m.to_vec(), v.to_vec());
        assert_eq!(a, b);
        let mut pb = pa;
        let g = [0.7, 0.0, -0.4, 0.2];
        a.step(&mut pa, &g);
        b.step(&mut pb, &g);
        assert_eq!(pa, pb);
        assert_eq!(b.step_count(), 6);
    }

    /// set_lr scales the step (t > 1 so that it is not the sign step).
    #[test]
    fn adam_step_is_proportional_to_lr() {
        let g = [0.3f32, -0.8];
        let run = |lr: f32| {
            let mut a = Adam::new(2, 1.0);
            a.set_lr(lr);
            assert_eq!(a.lr(), lr);
            let mut p = [0.0f32; 2];
            a.step(&mut p, &g);
            a.step(&mut p, &[0.1, 0.1]);
            p
        };
        let (p1, p2) = (run(1e-3), run(2e-3));
        for (a, b) in p1.iter().zip(&p2) {
            assert!((2.0 * a - b).abs() <= 1e-9, "{a} {b}");
        }
    }

    #[test]
    #[should_panic(expected = "grad length")]
    fn adam_refuses_a_wrong_length() {
        Adam::new(3, 0.1).step(&mut [0.0; 3], &[0.0; 2]);
    }

    fn norm(v: &[f32]) -> f64 {
        v.iter().map(|&x| f64::from(x).powi(2)).sum::<f64>().sqrt()
    }

    #[test]
    fn clipping_rescales_to_max_norm_and_keeps_direction() {
        // ‖(3, 4)‖ = 5 → (0.6, 0.8) at max 1.
        let mut g = [3.0f32, 4.0];
        assert_eq!(clip_grad_norm(&mut g, 1.0), 5.0);
        assert!(close(g[0], 0.6, 1e-7) && close(g[1], 0.8, 1e-7), "{g:?}");

        // Long vector (not a multiple of the 8 lanes): the norm after is max_norm to f32 rounding.
        let mut g: Vec<f32> = (0..1003)
            .map(|i| ((i * 37 % 101) as f32 - 50.0) * 0.01)
            .collect();
        let before = norm(&g);
        let orig = g.clone();
        let reported = clip_grad_norm(&mut g, 0.5);
        assert!((f64::from(reported) - before).abs() <= 1e-6 * before);
        assert!((norm(&g) - 0.5).abs() <= 0.5 * 1e-6, "{}", norm(&g));
        let s = f64::from(g[1]) / f64::from(orig[1]);
        for (a, b) in g.iter().zip(&orig) {
            assert!(
                (f64::from(*a) - s * f64::from(*b)).abs() <= 1e-7,
                "not a uniform rescale"
            );
        }
    }

    #[test]
    fn clipping_leaves_small_gradients_untouched() {
        let orig = [0.3f32, -0.4, 0.0, 1e-3];
        let mut g = orig;
        let n = clip_grad_norm(&mut g, 0.6);
        assert!(close(n, norm(&orig), 1e-7));
        assert_eq!(g, orig);
        // Exactly at the limit: untouched too.
        let mut g = [3.0f32, 4.0];
        assert_eq!(clip_grad_norm(&mut g, 5.0), 5.0);
        assert_eq!(g, [3.0, 4.0]);
        assert_eq!(clip_grad_norm(&mut [], 1.0), 0.0);
    }

    #[test]
    fn clipping_reports_non_finite_norm_without_touching() {
        let mut g = [1.0f32, f32::INFINITY, 2.0];
        assert_eq!(clip_grad_norm(&mut g, 1.0), f32::INFINITY);
        assert_eq!(g, [1.0, f32::INFINITY, 2.0]);
        let mut g = [1.0f32, f32::NAN];
        assert!(clip_grad_norm(&mut g, 1.0).is_nan());
        assert_eq!(g[0], 1.0);
    }

    #[test]
    fn the_learning_rate_drops_at_its_episode() {
        assert_eq!(lr_at(1e-3, 5_000, 0.1, 0), 1e-3);
        assert_eq!(lr_at(1e-3, 5_000, 0.1, 4_999), 1e-3);
        assert_eq!(lr_at(1e-3, 5_000, 0.1, 5_000), 1e-3 * 0.1);
        assert_eq!(lr_at(1e-3, 5_000, 0.1, 25_000), 1e-3 * 0.1);
        // From the very start.
        assert_eq!(lr_at(2.0, 0, 0.5, 0), 1.0);
    }
}
