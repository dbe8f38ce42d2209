//! The network itself: shape, flat parameters, initialisation, forward (one row or a batch) and
//! backward.

use std::fmt;
use std::ops::Range;

use super::gemm::{Kernel, MatMut, MatRef, gemm};

/// The activation of the last layer. Hidden layers are always ReLU.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Head {
    /// y = tanh(z) ∈ (−1, 1): the actor, whose outputs are then mapped affinely onto each action
    /// range (the paper: "normalized to valid ranges via tanh activation").
    Tanh,
    /// y = z: the critic, whose Q has no natural bound.
    Linear,
}

/// Layer widths `[n_in, h1, …, n_out]` and the head. At least two sizes, none zero.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct MlpShape {
    pub sizes: Vec<usize>,
    pub head: Head,
}

impl MlpShape {
    /// Σ_l (n_in,l · n_out,l + n_out,l): every weight and bias, the length of [`Mlp::params`].
    pub fn n_params(&self) -> usize {
        self.sizes.windows(2).map(|w| w[0] * w[1] + w[1]).sum()
    }

    /// Number of affine layers (`sizes.len() − 1`; 0 for an invalid shape).
    pub fn n_layers(&self) -> usize {
        self.sizes.len().saturating_sub(1)
    }

    /// Refuses the shapes the code cannot run: fewer than two sizes, or a zero width (a zero
    /// width would make every later layer a constant and hide a configuration mistake).
    pub fn validate(&self) -> Result<(), NnError> {
        if self.sizes.len() < 2 || self.sizes.contains(&0) {
            return Err(NnError::Shape {
                sizes: self.sizes.clone(),
            });
        }
        Ok(())
    }

    fn layers(&self) -> Vec<Layer> {
        let mut off = 0;
        self.sizes
            .windows(2)
            .map(|w| {
                let l = Layer {
                    n_in: w[0],
                    n_out: w[1],
                    w: off,
                    b: off + w[0] * w[1],
                };
                off = l.b + l.n_out;
                l
            })
            .collect()
    }

    /// Widest hidden layer: what a single-row forward must hold between layers.
    fn max_hidden(&self) -> usize {
        let n = self.sizes.len();
        if n <= 2 {
            0
        } else {
            self.sizes[1..n - 1].iter().copied().max().unwrap_or(0)
        }
    }
}

/// What can go wrong building a network from outside data (a checkpoint, a published policy).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NnError {
    #[error("MLP shape {sizes:?}: needs at least [n_in, n_out] and no zero width")]
    Shape { sizes: Vec<usize> },
    #[error("MLP shape {sizes:?} has {expected} parameters, got {got}")]
    ParamCount {
        sizes: Vec<usize>,
        expected: usize,
        got: usize,
    },
}

/// How the head (last) layer's weights are drawn; hidden layers are always He.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HeadInit {
    /// Glorot & Bengio (2010) uniform, U(±√(6 / (n_in + n_out))): keeps the head's output
    /// variance near its input's, which suits both tanh (its linear region) and a linear head.
    Xavier,
    /// U(±a). DDPG (Lillicrap et al. 2016, §7) uses a = 3·10⁻³ so that the first actions sit near
    /// the middle of their ranges (tanh ≈ 0, unsaturated) and the first Q estimates near 0.
    Uniform(f32),
}

/// One affine layer's place in the flat parameter vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Layer {
    n_in: usize,
    n_out: usize,
    /// Offset of W (n_out × n_in, row-major).
    w: usize,
    /// Offset of b (n_out), right after W.
    b: usize,
}

/// A fully connected network `y = head(W_L·relu(… relu(W_1·x + b_1) …) + b_L)` with all its
/// parameters in one flat vector, so that Adam, Polyak averaging, gradient clipping, checkpoints
/// and the wire see a single `[f32]` and never the layer structure.
///
/// Layout of [`Mlp::params`]: for each layer in order, W (n_out × n_in, row-major: row o holds
/// the weights into output o) then b (n_out).
#[derive(Clone)]
pub struct Mlp {
    shape: MlpShape,
    params: Vec<f32>,
    layers: Vec<Layer>,
    kernel: Kernel,
}

impl fmt::Debug for Mlp {
    // The parameters (hundreds of thousands of floats) are left out on purpose.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Mlp")
            .field("shape", &self.shape)
            .field("n_params", &self.params.len())
            .field("kernel", &self.kernel)
            .finish_non_exhaustive()
    }
}

impl Mlp {
    /// He initialisation on the ReLU layers and Glorot on the head, biases 0; the same as
    /// [`Mlp::with_head_init`] with [`HeadInit::Xavier`].
    ///
    /// # Panics
    /// If the shape is invalid ([`MlpShape::validate`]).
    pub fn new(shape: MlpShape, rng: &mut impl rand::Rng) -> Mlp {
        Self::with_head_init(shape, HeadInit::Xavier, rng)
    }

    /// Hidden (ReLU) layers: He et al. (2015) in its uniform form, U(±√(6 / n_in)): variance
    /// 2 / n_in, which keeps the pre-activation variance constant through ReLU layers (half of
    /// each layer's outputs are zeroed). Uniform rather than Gaussian so that no draw is an
    /// outlier. Head: `head_init`. All biases 0.
    ///
    /// The rng is consumed as one `random::<f32>()` per weight, layer by layer, row-major, each
    /// mapped to `(2u − 1)·bound`: the same seed gives the same network bit for bit.
    ///
    /// # Panics
    /// If the shape is invalid ([`MlpShape::validate`]).
    pub fn with_head_init(shape: MlpShape, head_init: HeadInit, rng: &mut impl rand::Rng) -> Mlp {
        if let Err(e) = shape.validate() {
            panic!("Mlp::new: {e}");
        }
        let layers = shape.layers();
        let mut params = vec![0.0f32; shape.n_params()];
        let last = layers.len() - 1;
        for (l, layer) in layers.iter().enumerate() {
            let bound = if l < last {
                (6.0 / layer.n_in as f64).sqrt() as f32
            } else {
                match head_init {
                    HeadInit::Xavier => (6.0 / (layer.n_in + layer.n_out) as f64).sqrt() as f32,
                    HeadInit::Uniform(a) => a,
                }
            };
            for w in &mut params[layer.w..layer.b] {
                let u: f32 = rng.random();
                *w = (2.0 * u - 1.0) * bound;
            }
        }
        Mlp {
            shape,
            params,
            layers,
            kernel: Kernel::DEFAULT,
        }
    }

    /// A network from parameters laid out as [`Mlp::params`] documents (a checkpoint, a policy
    /// received from the learner).
    pub fn from_params(shape: MlpShape, params: Vec<f32>) -> Result<Mlp, NnError> {
        shape.validate()?;
        let expected = shape.n_params();
        if params.len() != expected {
            return Err(NnError::ParamCount {
                sizes: shape.sizes,
                expected,
                got: params.len(),
            });
        }
        let layers = shape.layers();
        Ok(Mlp {
            shape,
            params,
            layers,
            kernel: Kernel::DEFAULT,
        })
    }

    pub fn shape(&self) -> &MlpShape {
        &self.shape
    }

    pub fn params(&self) -> &[f32] {
        &self.params
    }

    pub fn params_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }

    pub fn n_params(&self) -> usize {
        self.params.len()
    }

    pub fn n_in(&self) -> usize {
        self.shape.sizes[0]
    }

    pub fn n_out(&self) -> usize {
        self.shape.sizes[self.shape.sizes.len() - 1]
    }

    /// Layer `l`'s (W, b) views into [`Mlp::params`], for per-layer export (e.g. safetensors).
    ///
    /// # Panics
    /// If `l ≥ n_layers`.
    pub fn layer(&self, l: usize) -> (&[f32], &[f32]) {
        let ly = self.layers[l];
        (
            &self.params[ly.w..ly.b],
            &self.params[ly.b..ly.b + ly.n_out],
        )
    }

    /// The GEMM back end the batch paths use; only the bench should need another than
    /// [`Kernel::DEFAULT`].
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }

    pub fn set_kernel(&mut self, kernel: Kernel) {
        self.kernel = kernel;
    }

    /// One input row, no allocation (given a `scratch` made for this shape): the actor's path,
    /// one observation per UAV per step, where a GEMM's packing would cost more than the
    /// product. Plain dot products, so the result agrees with [`Mlp::forward`]'s row to rounding
    /// (≈1e-6 relative), not bit for bit.
    ///
    /// # Panics
    /// If `x.len() ≠ n_in` or `out.len() ≠ n_out`.
    pub fn forward_one(&self, x: &[f32], scratch: &mut Scratch, out: &mut [f32]) {
        assert_eq!(x.len(), self.n_in(), "forward_one: input length");
        assert_eq!(out.len(), self.n_out(), "forward_one: output length");
        let Scratch { a, b } = scratch;
        let (mut cur, mut nxt) = (a, b);
        let last = self.layers.len() - 1;
        for (l, ly) in self.layers.iter().enumerate() {
            let w = &self.params[ly.w..ly.b];
            let bias = &self.params[ly.b..ly.b + ly.n_out];
            let src: &[f32] = if l == 0 { x } else { &cur[..ly.n_in] };
            if l == last {
                dense_one(w, bias, src, out);
                head_in_place(self.shape.head, out);
            } else {
                if nxt.len() < ly.n_out {
                    // Only when the scratch was made for a narrower shape.
                    nxt.resize(ly.n_out, 0.0);
                }
                let dst = &mut nxt[..ly.n_out];
                dense_one(w, bias, src, dst);
                relu_in_place(dst);
                std::mem::swap(&mut cur, &mut nxt);
            }
        }
    }

    /// A batch of `batch` rows (`x` is batch × n_in, row-major), keeping every layer's
    /// activations in `cache` for [`Mlp::backward`]. Returns the batch × n_out outputs, which
    /// live in `cache`.
    ///
    /// Each layer is one GEMM, Z = X·Wᵀ (+ b), with Wᵀ read through swapped strides.
    ///
    /// # Panics
    /// If `x.len() ≠ batch · n_in`.
    pub fn forward<'c>(&self, x: &[f32], batch: usize, cache: &'c mut Cache) -> &'c [f32] {
        assert_eq!(
            x.len(),
            batch * self.n_in(),
            "forward: x must be batch × n_in"
        );
        cache.prepare(&self.shape, batch);
        cache.input.copy_from_slice(x);
        let last = self.layers.len() - 1;
        for (l, ly) in self.layers.iter().enumerate() {
            let Cache { input, acts, .. } = &mut *cache;
            let (done, rest) = acts.split_at_mut(l);
            let src: &[f32] = if l == 0 { input } else { &done[l - 1] };
            let dst = &mut rest[0][..];
            let w = &self.params[ly.w..ly.b];
            let bias = &self.params[ly.b..ly.b + ly.n_out];
            for row in dst.chunks_exact_mut(ly.n_out) {
                row.copy_from_slice(bias);
            }
            gemm(
                self.kernel,
                1.0,
                MatRef::row_major(src, batch, ly.n_in),
                MatRef::row_major(w, ly.n_out, ly.n_in).t(),
                1.0,
                MatMut::row_major(dst, batch, ly.n_out),
            );
            if l == last {
                head_in_place(self.shape.head, dst);
            } else {
                relu_in_place(dst);
            }
        }
        &cache.acts[last]
    }

    /// Backpropagation through the last [`Mlp::forward`] held in `cache`.
    ///
    /// `d_out` is ∂L/∂y (batch × n_out). ∂L/∂θ is ADDED into `grad` (len n_params, same layout as
    /// the parameters), so that several losses or several calls can accumulate before one
    /// optimiser step; the caller zeroes it. If `d_input` is given, ∂L/∂x (batch × n_in) is
    /// written there (overwritten, not added).
    ///
    /// With δ_L = ∂L/∂y ⊙ head′ and, going down, δ_{l−1} = (δ_l·W_l) ⊙ 1[a_{l−1} > 0]:
    /// ∂W_l = δ_lᵀ·a_{l−1}, ∂b_l = Σ_rows δ_l, ∂x = δ_1·W_1 — three GEMMs per layer at most.
    /// A loss averaged over the batch must carry its 1/batch in `d_out`.
    ///
    /// # Panics
    /// If `cache` holds no forward of a network of this shape, or a length is wrong.
    pub fn backward(
        &self,
        cache: &mut Cache,
        d_out: &[f32],
        grad: &mut [f32],
        d_input: Option<&mut [f32]>,
    ) {
        assert_eq!(
            grad.len(),
            self.params.len(),
            "backward: grad must have n_params entries"
        );
        let d_input = d_input.map(|d| (d, 0..self.n_in()));
        self.backprop(cache, d_out, Some(grad), d_input);
    }

    /// ∂L/∂x restricted to the input columns `cols` (written to `d_input`, batch × cols.len()),
    /// without any parameter gradient.
    ///
    /// This is the MADDPG actor update's use of the critic: it needs ∂Q/∂a_i, a few columns of
    /// the critic's input, and no critic gradient. Skipping every ∂W and all but `cols` of the
    /// first layer's ∂x removes more than half of the GEMM work of a full [`Mlp::backward`].
    ///
    /// # Panics
    /// As [`Mlp::backward`], or if `cols` is not inside `0..n_in`.
    pub fn backward_input(
        &self,
        cache: &mut Cache,
        d_out: &[f32],
        cols: Range<usize>,
        d_input: &mut [f32],
    ) {
        assert!(
            cols.start <= cols.end && cols.end <= self.n_in(),
            "backward_input: cols {cols:?} outside 0..{}",
            self.n_in()
        );
        self.backprop(cache, d_out, None, Some((d_input, cols)));
    }

    fn backprop(
        &self,
        cache: &mut Cache,
        d_out: &[f32],
        mut grad: Option<&mut [f32]>,
        d_input: Option<(&mut [f32], Range<usize>)>,
    ) {
        assert!(
            cache.valid && cache.sizes == self.shape.sizes,
            "backward: the cache holds no forward of a {:?} network",
            self.shape.sizes
        );
        let batch = cache.batch;
        assert_eq!(
            d_out.len(),
            batch * self.n_out(),
            "backward: d_out must be batch × n_out"
        );
        if let Some((d, cols)) = &d_input {
            assert_eq!(
                d.len(),
                batch * cols.len(),
                "backward: d_input must be batch × (input columns)"
            );
        }
        let Cache {
            input,
            acts,
            delta,
            delta_prev,
            ..
        } = cache;
        let last = self.layers.len() - 1;
        // The two δ buffers trade places at every layer; giving both the widest layer's room up
        // front makes the first backward at a batch size the only one that allocates.
        let room = batch * self.shape.sizes.iter().copied().max().unwrap_or(0);
        for d in [&mut *delta, &mut *delta_prev] {
            if d.capacity() < room {
                d.reserve(room - d.len());
            }
        }

        // δ_L = ∂L/∂y ⊙ head′(z_L), head′ from the output: tanh′ = 1 − y².
        delta.resize(d_out.len(), 0.0);
        match self.shape.head {
            Head::Linear => delta.copy_from_slice(d_out),
            Head::Tanh => {
                for ((d, &g), &y) in delta.iter_mut().zip(d_out).zip(&acts[last]) {
                    *d = g * (1.0 - y * y);
                }
            }
        }

        let mut d_input = d_input;
        for l in (0..self.layers.len()).rev() {
            let ly = self.layers[l];
            let a_prev: &[f32] = if l == 0 { input } else { &acts[l - 1] };
            let w = &self.params[ly.w..ly.b];
            if let Some(grad) = grad.as_deref_mut() {
                let (gw, gb) = grad[ly.w..ly.b + ly.n_out].split_at_mut(ly.n_in * ly.n_out);
                // ∂W_l += δ_lᵀ·a_{l−1}: (n_out × batch)·(batch × n_in), δᵀ by strides.
                gemm(
                    self.kernel,
                    1.0,
                    MatRef::row_major(delta, batch, ly.n_out).t(),
                    MatRef::row_major(a_prev, batch, ly.n_in),
                    1.0,
                    MatMut::row_major(gw, ly.n_out, ly.n_in),
                );
                for row in delta.chunks_exact(ly.n_out) {
                    for (g, &d) in gb.iter_mut().zip(row) {
                        *g += d;
                    }
                }
            }
            if l > 0 {
                // δ_{l−1} = (δ_l·W_l) ⊙ relu′, relu′ read off the stored output (a > 0 ⇔ z > 0).
                delta_prev.resize(batch * ly.n_in, 0.0);
                gemm(
                    self.kernel,
                    1.0,
                    MatRef::row_major(delta, batch, ly.n_out),
                    MatRef::row_major(w, ly.n_out, ly.n_in),
                    0.0,
                    MatMut::row_major(delta_prev, batch, ly.n_in),
                );
                for (d, &a) in delta_prev.iter_mut().zip(a_prev) {
                    *d = if a <= 0.0 { 0.0 } else { *d };
                }
                std::mem::swap(delta, delta_prev);
            } else if let Some((dx, cols)) = d_input.take() {
                // ∂x[:, cols] = δ_1·W_1[:, cols]: the column block of W_1 is a strided view.
                let n = cols.len();
                gemm(
                    self.kernel,
                    1.0,
                    MatRef::row_major(delta, batch, ly.n_out),
                    MatRef::new(&w[cols.start..], ly.n_out, n, ly.n_in, 1),
                    0.0,
                    MatMut::row_major(dx, batch, n),
                );
            }
        }
    }
}

/// y = W·x + b for one row.
fn dense_one(w: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) {
    let n_in = x.len();
    for ((yo, row), &bo) in y.iter_mut().zip(w.chunks_exact(n_in)).zip(b) {
        *yo = bo + dot(row, x);
    }
}

/// Eight independent partial sums, so the loop vectorises (and is not one serial add chain).
fn dot(a: &[f32], b: &[f32]) -> f32 {
    const L: usize = 8;
    let (ca, cb) = (a.chunks_exact(L), b.chunks_exact(L));
    let tail: f32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    let mut acc = [0.0f32; L];
    for (x, y) in ca.zip(cb) {
        for i in 0..L {
            acc[i] += x[i] * y[i];
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// max(z, 0), written so that NaN stays NaN (`f32::max` would turn it into 0 and hide a
/// diverged network). An unconditional store of a select: a conditional store does not
/// vectorise and mispredicts on half of the (random-signed) elements, which cost 15 % of a
/// critic forward.
fn relu_in_place(v: &mut [f32]) {
    for x in v {
        *x = if *x < 0.0 { 0.0 } else { *x };
    }
}

fn head_in_place(head: Head, v: &mut [f32]) {
    match head {
        Head::Linear => {}
        Head::Tanh => v.iter_mut().for_each(|x| *x = x.tanh()),
    }
}

/// Between-layer buffers for [`Mlp::forward_one`]: two rows as wide as the widest hidden layer,
/// used alternately.
#[derive(Debug, Clone, Default)]
pub struct Scratch {
    a: Vec<f32>,
    b: Vec<f32>,
}

impl Scratch {
    pub fn new(shape: &MlpShape) -> Scratch {
        let n = shape.max_hidden();
        Scratch {
            a: vec![0.0; n],
            b: vec![0.0; n],
        }
    }
}

/// The activations of one batch forward, and the backward's δ buffers.
///
/// Buffers only ever grow (`Vec::resize` within capacity), so once a cache has seen a batch size
/// for a shape, later forwards and backwards at that size or smaller allocate nothing. One cache
/// per network (or reuse one for several networks of the same shape, one forward/backward at a
/// time: `backward` must follow the `forward` it differentiates).
#[derive(Debug, Clone, Default)]
pub struct Cache {
    /// Shape and batch of the forward held, checked by `backward`.
    sizes: Vec<usize>,
    batch: usize,
    valid: bool,
    /// Copy of the input: ∂W_1 needs it, and the caller's slice is not borrowed past `forward`.
    input: Vec<f32>,
    /// acts[l] = output of layer l after its activation, batch × sizes[l + 1].
    acts: Vec<Vec<f32>>,
    delta: Vec<f32>,
    delta_prev: Vec<f32>,
}

impl Cache {
    pub fn new() -> Cache {
        Cache::default()
    }

    fn prepare(&mut self, shape: &MlpShape, batch: usize) {
        let sizes = &shape.sizes[..];
        if self.sizes != sizes {
            self.sizes.clear();
            self.sizes.extend_from_slice(sizes);
        }
        self.batch = batch;
        self.valid = true;
        self.input.resize(batch * sizes[0], 0.0);
        self.acts.resize_with(sizes.len() - 1, Vec::new);
        for (a, &n) in self.acts.iter_mut().zip(&sizes[1..]) {
            a.resize(batch * n, 0.0);
        }
    }

    /// Where every buffer lives and how much it holds, for the no-allocation test.
    #[cfg(test)]
    pub(super) fn buffers(&self) -> Vec<(*const f32, usize)> {
        let mut v = vec![(self.input.as_ptr(), self.input.capacity())];
        v.extend(self.acts.iter().map(|a| (a.as_ptr(), a.capacity())));
        v.push((self.delta.as_ptr(), self.delta.capacity()));
        v.push((self.delta_prev.as_ptr(), self.delta_prev.capacity()));
        v
    }
}
