//! C ← α·A·B + β·C on strided f32 views, behind one safe entry point with two back ends.
//!
//! Every product the MLP needs is one GEMM over row-major buffers, some with an operand read
//! transposed: forward `Z = X·Wᵀ`, the weight gradient `∂W = Δᵀ·X`, the input gradient
//! `∂X = Δ·W`. A transpose is only a swap of the two strides ([`MatRef::t`]), so no operand is
//! ever copied.
//!
//! Two kernels exist so that the bench can compare them on the MADDPG shapes:
//! - [`Kernel::MatrixMultiply`] calls `matrixmultiply::sgemm` directly (packing + a microkernel
//!   picked at run time, AVX-512F, else AVX2+FMA, else AVX, else SSE2, so the workspace's
//!   baseline x86-64 build still gets the wide kernels; threaded over the physical cores,
//!   `MATMUL_NUM_THREADS` overrides).
//! - [`Kernel::Nalgebra`] wraps the same buffers as strided `nalgebra` views and calls
//!   `Matrix::gemm`. For dynamic matrices with every dimension above 5 nalgebra forwards to the
//!   same `matrixmultiply::sgemm`; below that (the critic's 256 → 1 head, the actor's 128 → 3) it
//!   runs its own column-by-column loop, which in 0.34.2 reads and writes out of bounds on
//!   columns with a row stride above 1 (dimforge/nalgebra#1616); the wrapper transposes the
//!   problem or copies an operand to column-major so that this never happens.
//!
//! The bench (`shared/benches/nn.rs`) measured both; [`Kernel::DEFAULT`] is the winner.

use nalgebra::{DMatrixView, DMatrixViewMut, Dyn};

/// Which implementation multiplies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Kernel {
    MatrixMultiply,
    Nalgebra,
}

impl Kernel {
    /// What the MLP uses unless told otherwise. The two tie on the large products (nalgebra
    /// forwards to the same sgemm) and direct sgemm is faster on the thin head products, where
    /// nalgebra's fallback loop is a strided scalar loop: on a 2-vCPU Xeon (Sapphire Rapids,
    /// AVX-512) the critic head's 256×256×1 forward product took 38–45 µs against 175–235 µs,
    /// the actor forward at batch 256 185 µs against 265–370 µs, and the critic forward +
    /// backward (kernels interleaved) 2.4 ms against 2.6 ms at batch 256.
    pub const DEFAULT: Kernel = Kernel::MatrixMultiply;

    /// Both, for benches and tests.
    pub const ALL: [Kernel; 2] = [Kernel::MatrixMultiply, Kernel::Nalgebra];
}

impl Default for Kernel {
    fn default() -> Self {
        Kernel::DEFAULT
    }
}

/// Highest index a `rows × cols` view with strides `rs`, `cs` touches, plus one; 0 if empty.
fn span(rows: usize, cols: usize, rs: usize, cs: usize) -> usize {
    if rows == 0 || cols == 0 {
        0
    } else {
        (rows - 1) * rs + (cols - 1) * cs + 1
    }
}

/// A read-only `rows × cols` matrix inside a slice: element (i, j) is `data[i·rs + j·cs]`.
#[derive(Debug, Clone, Copy)]
pub struct MatRef<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

impl<'a> MatRef<'a> {
    /// # Panics
    /// If the view reaches past the end of `data`: the bounds are checked once here so that
    /// [`gemm`] can hand raw pointers to the kernel.
    pub fn new(data: &'a [f32], rows: usize, cols: usize, rs: usize, cs: usize) -> Self {
        assert!(
            span(rows, cols, rs, cs) <= data.len(),
            "MatRef: {rows}×{cols} with strides ({rs}, {cs}) needs {} values, slice has {}",
            span(rows, cols, rs, cs),
            data.len()
        );
        MatRef {
            data,
            rows,
            cols,
            rs,
            cs,
        }
    }

    /// Dense row-major `rows × cols` (row stride `cols`).
    pub fn row_major(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self::new(data, rows, cols, cols, 1)
    }

    /// The transpose, as the same memory read with the strides swapped.
    pub fn t(self) -> Self {
        MatRef {
            data: self.data,
            rows: self.cols,
            cols: self.rows,
            rs: self.cs,
            cs: self.rs,
        }
    }

    pub fn rows(&self) -> usize {
        self.rows
    }

    pub fn cols(&self) -> usize {
        self.cols
    }
}

/// A writable `rows × cols` matrix inside a slice whose elements never alias one another (checked
/// at construction: the threaded kernel writes elements from several threads, so two logical
/// elements sharing a location would be a data race).
#[derive(Debug)]
pub struct MatMut<'a> {
    data: &'a mut [f32],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

impl<'a> MatMut<'a> {
    /// # Panics
    /// If the view reaches past the end of `data`, or if its strides let two elements overlap.
    pub fn new(data: &'a mut [f32], rows: usize, cols: usize, rs: usize, cs: usize) -> Self {
        assert!(
            span(rows, cols, rs, cs) <= data.len(),
            "MatMut: {rows}×{cols} with strides ({rs}, {cs}) needs {} values, slice has {}",
            span(rows, cols, rs, cs),
            data.len()
        );
        // Sufficient for injectivity: one stride steps over a whole row/column of the other.
        let disjoint = rows <= 1 && (cols <= 1 || cs >= 1)
            || cols <= 1 && rs >= 1
            || cs >= 1 && rs >= cols * cs
            || rs >= 1 && cs >= rows * rs;
        assert!(
            disjoint,
            "MatMut: strides ({rs}, {cs}) make elements of a {rows}×{cols} view overlap"
        );
        MatMut {
            data,
            rows,
            cols,
            rs,
            cs,
        }
    }

    /// Dense row-major `rows × cols`.
    pub fn row_major(data: &'a mut [f32], rows: usize, cols: usize) -> Self {
        Self::new(data, rows, cols, cols, 1)
    }

    /// The transpose, as the same memory written with the strides swapped.
    pub fn t(self) -> Self {
        MatMut {
            data: self.data,
            rows: self.cols,
            cols: self.rows,
            rs: self.cs,
            cs: self.rs,
        }
    }

    pub fn rows(&self) -> usize {
        self.rows
    }

    pub fn cols(&self) -> usize {
        self.cols
    }
}

/// C ← α·A·B + β·C, with A `m × k`, B `k × n`, C `m × n`.
///
/// With β = 0, C is only written, never read (so it may hold garbage, NaN included), as BLAS
/// and both kernels promise.
///
/// # Panics
/// If the dimensions do not chain.
pub fn gemm(kernel: Kernel, alpha: f32, a: MatRef<'_>, b: MatRef<'_>, beta: f32, c: MatMut<'_>) {
    assert_eq!(
        a.cols, b.rows,
        "gemm: A is {}×{}, B is {}×{}",
        a.rows, a.cols, b.rows, b.cols
    );
    assert_eq!(
        (c.rows, c.cols),
        (a.rows, b.cols),
        "gemm: C is {}×{}, A·B is {}×{}",
        c.rows,
        c.cols,
        a.rows,
        b.cols
    );
    if c.rows == 0 || c.cols == 0 {
        return;
    }
    match kernel {
        Kernel::MatrixMultiply => sgemm_mm(alpha, a, b, beta, c),
        Kernel::Nalgebra => sgemm_na(alpha, a, b, beta, c),
    }
}

/// Caps the threads one `matrixmultiply` product may use at `threads`, unless the user chose
/// with `MATMUL_NUM_THREADS`; returns the cap in force. matrixmultiply reads the variable once,
/// at its first product. Why cap: its workers wait by yielding in a loop, so on a host whose
/// cores also run actors they take time from the actors (measured in docs/performance.md).
///
/// # Safety
/// Sets an environment variable: call it before any other thread of the process exists.
pub unsafe fn cap_threads_unless_chosen(threads: usize) -> String {
    const VAR: &str = "MATMUL_NUM_THREADS";
    match std::env::var(VAR) {
        Ok(v) if !v.is_empty() => v,
        _ => {
            let v = threads.max(1).to_string();
            // SAFETY: the caller guarantees no other thread reads or writes the environment.
            unsafe { std::env::set_var(VAR, &v) };
            v
        }
    }
}

fn sgemm_mm(alpha: f32, a: MatRef<'_>, b: MatRef<'_>, beta: f32, c: MatMut<'_>) {
    // Strides of slices fit in isize: a slice never exceeds isize::MAX bytes.
    let s = |x: usize| x as isize;
    // SAFETY: MatRef/MatMut checked at construction that every (i, j) index lies inside its
    // slice and that C's elements are pairwise distinct; `gemm` checked that the dimensions
    // chain; C is borrowed mutably, so it cannot alias A or B.
    unsafe {
        matrixmultiply::sgemm(
            a.rows,
            a.cols,
            b.cols,
            alpha,
            a.data.as_ptr(),
            s(a.rs),
            s(a.cs),
            b.data.as_ptr(),
            s(b.rs),
            s(b.cs),
            beta,
            c.data.as_mut_ptr(),
            s(c.rs),
            s(c.cs),
        );
    }
}

fn view<'a>(m: MatRef<'a>) -> DMatrixView<'a, f32, Dyn, Dyn> {
    DMatrixView::from_slice_with_strides_generic(
        m.data,
        Dyn(m.rows),
        Dyn(m.cols),
        Dyn(m.rs),
        Dyn(m.cs),
    )
}

fn view_mut<'a>(m: MatMut<'a>) -> DMatrixViewMut<'a, f32, Dyn, Dyn> {
    DMatrixViewMut::from_slice_with_strides_generic(
        m.data,
        Dyn(m.rows),
        Dyn(m.cols),
        Dyn(m.rs),
        Dyn(m.cs),
    )
}

/// nalgebra hands a dynamic product to `matrixmultiply` only when every dimension exceeds this;
/// otherwise it runs its own column-by-column loop.
const NALGEBRA_SMALL_DIM: usize = 5;

/// Whether nalgebra's column walk (`axcpy`) is sound on this operand: in 0.34.2 it loops over
/// the bounding-box length of a strided column instead of its element count, reading and writing
/// out of bounds whenever the row stride exceeds 1 (dimforge/nalgebra#1616, open).
fn columns_walkable(rows: usize, rs: usize) -> bool {
    rows <= 1 || rs == 1
}

fn sgemm_na(alpha: f32, a: MatRef<'_>, b: MatRef<'_>, beta: f32, c: MatMut<'_>) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    if k == 0 {
        // Empty A and B views would fail nalgebra's length check, and the product is just
        // C ← β·C (not reading C when β = 0).
        let mut cv = view_mut(c);
        if beta == 0.0 {
            cv.fill(0.0)
        } else {
            cv *= beta
        }
        return;
    }
    if m > NALGEBRA_SMALL_DIM && n > NALGEBRA_SMALL_DIM && k > NALGEBRA_SMALL_DIM {
        view_mut(c).gemm(alpha, &view(a), &view(b), beta);
        return;
    }
    // nalgebra's own loop walks the columns of its left operand and of its output. Pick the
    // orientation, C = A·B or Cᵀ = Bᵀ·Aᵀ, that needs the fewest elements copied into
    // column-major buffers to make those walks sound (usually none: the MLP's thin products
    // mostly have a unit stride on the right side in one of the two).
    let copies = |lhs: &MatRef<'_>, out: &MatMut<'_>| {
        let l = if columns_walkable(lhs.rows, lhs.rs) {
            0
        } else {
            lhs.rows * lhs.cols
        };
        let o = if columns_walkable(out.rows, out.rs) {
            0
        } else {
            2 * out.rows * out.cols
        };
        l + o
    };
    let direct = copies(&a, &c);
    let (bt, ct) = (b.t(), c.t());
    if copies(&bt, &ct) < direct {
        small_na(alpha, bt, a.t(), beta, ct);
    } else {
        small_na(alpha, a, b, beta, ct.t());
    }
}

/// out ← α·lhs·rhs + β·out through nalgebra's small-product loop, with `lhs` and `out` moved to
/// column-major buffers first where their row stride would make that loop unsound.
fn small_na(alpha: f32, lhs: MatRef<'_>, rhs: MatRef<'_>, beta: f32, out: MatMut<'_>) {
    let col_major = |m: &MatRef<'_>| -> Vec<f32> {
        (0..m.cols)
            .flat_map(|j| (0..m.rows).map(move |i| (i, j)))
            .map(|(i, j)| m.data[i * m.rs + j * m.cs])
            .collect()
    };
    let lhs_buf;
    let lhs = if columns_walkable(lhs.rows, lhs.rs) {
        lhs
    } else {
        lhs_buf = col_major(&lhs);
        MatRef::new(&lhs_buf, lhs.rows, lhs.cols, 1, lhs.rows)
    };
    if columns_walkable(out.rows, out.rs) {
        view_mut(out).gemm(alpha, &view(lhs), &view(rhs), beta);
        return;
    }
    let MatMut {
        data,
        rows,
        cols,
        rs,
        cs,
    } = out;
    let mut buf = if beta == 0.0 {
        vec![0.0; rows * cols]
    } else {
        col_major(&MatRef {
            data,
            rows,
            cols,
            rs,
            cs,
        })
    };
    view_mut(MatMut::new(&mut buf, rows, cols, 1, rows)).gemm(alpha, &view(lhs), &view(rhs), beta);
    for j in 0..cols {
        for i in 0..rows {
            data[i * rs + j * cs] = buf[j * rows + i];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Naive triple loop in f64 over the same strided layout.
    fn reference(
        alpha: f32,
        a: &MatRef<'_>,
        b: &MatRef<'_>,
        beta: f32,
        c0: &[f32],
        (c_rs, c_cs): (usize, usize),
    ) -> Vec<f64> {
        let (m, k, n) = (a.rows, a.cols, b.cols);
        let mut out = vec![0.0f64; m * n];
        for i in 0..m {
            for j in 0..n {
                let mut s = 0.0f64;
                for p in 0..k {
                    s += f64::from(a.data[i * a.rs + p * a.cs])
                        * f64::from(b.data[p * b.rs + j * b.cs]);
                }
                let prev = if beta == 0.0 {
                    0.0
                } else {
                    f64::from(beta) * f64::from(c0[i * c_rs + j * c_cs])
                };
                out[i * n + j] = f64::from(alpha) * s + prev;
            }
        }
        out
    }

    fn filled(len: usize, seed: u32) -> Vec<f32> {
        // A cheap deterministic pattern with both signs and no structure a kernel could exploit.
        (0..len)
            .map(|i| {
                let x = (i as u32)
                    .wrapping_mul(2_654_435_761)
                    .wrapping_add(seed.wrapping_mul(40_503));
                (x >> 8) as f32 / (1u32 << 24) as f32 - 0.5
            })
            .collect()
    }

    /// Every combination of transposed operands, β ∈ {0, 1, ½}, α ≠ 1, shapes on both sides of
    /// nalgebra's small-dimension threshold (5), and C stored row-major, column-major or with
    /// both strides above 1 (which forces the nalgebra wrapper's copy-out path), all inside a
    /// larger buffer whose other elements must stay untouched; against the f64 loop.
    #[test]
    fn both_kernels_match_naive_product_for_all_layouts() {
        let shapes = [
            (1, 1, 1),
            (3, 4, 2),
            (7, 9, 6),
            (17, 33, 1),
            (1, 40, 12),
            (64, 31, 29),
        ];
        for kernel in Kernel::ALL {
            for &(m, k, n) in &shapes {
                let c_layouts = [(n + 3, 1), (1, m + 2), (2 * n + 1, 2)];
                for (ta, tb) in [(false, false), (true, false), (false, true), (true, true)] {
                    for (c_rs, c_cs) in c_layouts {
                        for beta in [0.0f32, 1.0, 0.5] {
                            let a_buf = filled(m * k, 1);
                            let b_buf = filled(k * n, 2);
                            let a = if ta {
                                MatRef::row_major(&a_buf, k, m).t()
                            } else {
                                MatRef::row_major(&a_buf, m, k)
                            };
                            let b = if tb {
                                MatRef::row_major(&b_buf, n, k).t()
                            } else {
                                MatRef::row_major(&b_buf, k, n)
                            };
                            let mut c_buf = filled(span(m, n, c_rs, c_cs) + 2, 3);
                            if beta == 0.0 {
                                // β = 0 must not read C: poison it.
                                c_buf.iter_mut().for_each(|x| *x = f32::NAN);
                            }
                            let want = reference(0.75, &a, &b, beta, &c_buf, (c_rs, c_cs));
                            let before = c_buf.clone();
                            let c = MatMut::new(&mut c_buf, m, n, c_rs, c_cs);
                            gemm(kernel, 0.75, a, b, beta, c);
                            let mut in_c = vec![false; before.len()];
                            for i in 0..m {
                                for j in 0..n {
                                    let at = i * c_rs + j * c_cs;
                                    in_c[at] = true;
                                    let (got, w) = (f64::from(c_buf[at]), want[i * n + j]);
                                    assert!(
                                        (got - w).abs() <= 1e-5 * (1.0 + w.abs()),
                                        "{kernel:?} {m}×{k}×{n} ta={ta} tb={tb} C strides \
                                         ({c_rs},{c_cs}) β={beta}: ({i},{j}) {got} vs {w}"
                                    );
                                }
                            }
                            for (at, (x, y)) in c_buf.iter().zip(&before).enumerate() {
                                assert!(
                                    in_c[at] || x.to_bits() == y.to_bits(),
                                    "{kernel:?} {m}×{k}×{n} C strides ({c_rs},{c_cs}): wrote {at}"
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn empty_inner_dimension_scales_c() {
        for kernel in Kernel::ALL {
            let (a, b) = ([0.0f32; 0], [0.0f32; 0]);
            let mut c = vec![2.0f32; 6];
            gemm(
                kernel,
                1.0,
                MatRef::row_major(&a, 2, 0),
                MatRef::row_major(&b, 0, 3),
                0.5,
                MatMut::row_major(&mut c, 2, 3),
            );
            assert_eq!(c, vec![1.0; 6], "{kernel:?}");
            let mut c = vec![f32::NAN; 6];
            gemm(
                kernel,
                1.0,
                MatRef::row_major(&a, 2, 0),
                MatRef::row_major(&b, 0, 3),
                0.0,
                MatMut::row_major(&mut c, 2, 3),
            );
            assert_eq!(c, vec![0.0; 6], "{kernel:?}");
        }
    }

    #[test]
    #[should_panic(expected = "needs 7 values")]
    fn view_past_the_end_is_refused() {
        let d = [0.0f32; 6];
        let _ = MatRef::new(&d, 2, 3, 4, 1);
    }

    #[test]
    #[should_panic(expected = "overlap")]
    fn overlapping_output_is_refused() {
        let mut d = [0.0f32; 6];
        let _ = MatMut::new(&mut d, 3, 2, 1, 1);
    }

    #[test]
    #[should_panic(expected = "gemm: A is")]
    fn mismatched_dimensions_are_refused() {
        let (a, b) = ([0.0f32; 6], [0.0f32; 6]);
        let mut c = [0.0f32; 4];
        gemm(
            Kernel::DEFAULT,
            1.0,
            MatRef::row_major(&a, 2, 3),
            MatRef::row_major(&b, 2, 3),
            0.0,
            MatMut::row_major(&mut c, 2, 2),
        );
    }
}
