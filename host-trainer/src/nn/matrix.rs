//! Row-major `f32` matrices (batch x features) and the one matrix product everything uses.

use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicU64, Ordering};

/// A dense row-major `rows x cols` matrix of `f32`.
///
/// Batches are rows: a batch of 256 observations of dimension 4 is a `256 x 4` matrix. Resizing keeps
/// the allocation, so caches that are reused every update do not allocate after the first one.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Matrix {
    rows: usize,
    cols: usize,
    data: Vec<f32>,
}

impl Matrix {
    /// A `rows x cols` matrix of zeros.
    pub fn zeros(rows: usize, cols: usize) -> Self {
        Matrix {
            rows,
            cols,
            data: vec![0.0; rows * cols],
        }
    }

    /// Wraps row-major data.
    ///
    /// # Panics
    /// If `data.len() != rows * cols`.
    pub fn from_vec(rows: usize, cols: usize, data: Vec<f32>) -> Self {
        assert_eq!(
            data.len(),
            rows * cols,
            "Matrix::from_vec: {} values do not make a {rows} x {cols} matrix",
            data.len()
        );
        Matrix { rows, cols, data }
    }

    /// Builds a matrix from rows of equal length.
    ///
    /// # Panics
    /// If the rows differ in length.
    pub fn from_rows<R: AsRef<[f32]>>(rows: &[R]) -> Self {
        let cols = rows.first().map_or(0, |r| r.as_ref().len());
        let mut data = Vec::with_capacity(rows.len() * cols);
        for (i, r) in rows.iter().enumerate() {
            assert_eq!(
                r.as_ref().len(),
                cols,
                "Matrix::from_rows: row {i} has the wrong length"
            );
            data.extend_from_slice(r.as_ref());
        }
        Matrix {
            rows: rows.len(),
            cols,
            data,
        }
    }

    /// Number of rows (batch size).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of columns (features).
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// `(rows, cols)`.
    pub fn shape(&self) -> (usize, usize) {
        (self.rows, self.cols)
    }

    /// The row-major values.
    pub fn as_slice(&self) -> &[f32] {
        &self.data
    }

    /// The row-major values, mutable.
    pub fn as_mut_slice(&mut self) -> &mut [f32] {
        &mut self.data
    }

    /// Consumes the matrix, returning its row-major values.
    pub fn into_vec(self) -> Vec<f32> {
        self.data
    }

    /// Row `r`.
    pub fn row(&self, r: usize) -> &[f32] {
        &self.data[r * self.cols..(r + 1) * self.cols]
    }

    /// Row `r`, mutable.
    pub fn row_mut(&mut self, r: usize) -> &mut [f32] {
        &mut self.data[r * self.cols..(r + 1) * self.cols]
    }

    /// Element `(r, c)`.
    pub fn get(&self, r: usize, c: usize) -> f32 {
        self.data[r * self.cols + c]
    }

    /// Sets element `(r, c)`.
    pub fn set(&mut self, r: usize, c: usize, v: f32) {
        self.data[r * self.cols + c] = v;
    }

    /// Changes the shape, keeping the allocation; the contents are unspecified afterwards
    /// (callers overwrite them).
    pub fn resize(&mut self, rows: usize, cols: usize) {
        self.rows = rows;
        self.cols = cols;
        self.data.resize(rows * cols, 0.0);
    }

    /// Becomes a copy of `other`, reusing the allocation.
    pub fn copy_from(&mut self, other: &Matrix) {
        self.rows = other.rows;
        self.cols = other.cols;
        self.data.clear();
        self.data.extend_from_slice(&other.data);
    }

    /// Sets every element to `v`.
    pub fn fill(&mut self, v: f32) {
        self.data.iter_mut().for_each(|x| *x = v);
    }

    /// Writes `[a, b]` (columns side by side) into `self`; e.g. the critic input `[s, a]`.
    ///
    /// # Panics
    /// If `a` and `b` have different row counts.
    pub fn hcat_into(&mut self, a: &Matrix, b: &Matrix) {
        assert_eq!(a.rows, b.rows, "hcat: row counts differ");
        self.resize(a.rows, a.cols + b.cols);
        for r in 0..a.rows {
            let dst = &mut self.data[r * (a.cols + b.cols)..(r + 1) * (a.cols + b.cols)];
            dst[..a.cols].copy_from_slice(a.row(r));
            dst[a.cols..].copy_from_slice(b.row(r));
        }
    }

    /// Copies columns `start..start + width` into `out` (e.g. the action part of a critic's input gradient).
    pub fn columns_into(&self, start: usize, width: usize, out: &mut Matrix) {
        assert!(start + width <= self.cols, "columns out of range");
        out.resize(self.rows, width);
        for r in 0..self.rows {
            out.row_mut(r)
                .copy_from_slice(&self.row(r)[start..start + width]);
        }
    }

    /// Copies the given rows of `src` into `self` (gathering a mini-batch).
    pub fn gather_rows(&mut self, src: &Matrix, rows: &[usize]) {
        self.resize(rows.len(), src.cols);
        for (i, &r) in rows.iter().enumerate() {
            self.row_mut(i).copy_from_slice(src.row(r));
        }
    }
}

/// Whether a [`gemm`] operand is used as stored or transposed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Op {
    /// As stored.
    N,
    /// Transposed.
    T,
}

/// Floating-point operations (`2·m·k·n` per product) every [`gemm`] call of this process has done.
static GEMM_FLOP: AtomicU64 = AtomicU64::new(0);

/// The floating-point operations of all [`gemm`] calls so far, on every thread: what the
/// benchmarks divide by time for the trainer's GFLOP/s (one relaxed add per product, which costs
/// nothing next to the product).
pub fn gemm_flop() -> u64 {
    GEMM_FLOP.load(Ordering::Relaxed)
}

/// `C = alpha * op(A) * op(B) + beta * C` on raw row-major buffers, through the `gemm` crate
/// (`gemm::gemm`, single-threaded: `Parallelism::None`).
///
/// `op(A)` is `m x k`, `op(B)` is `k x n`, `C` is `m x n`. Transposition is done by strides, never by
/// copying. With `beta == 0` the old contents of `C` are ignored (even NaN), as in BLAS. The summation
/// order depends only on the shape and the CPU's instruction set, never on the thread or the buffers'
/// alignment, so results are deterministic.
///
/// # Panics
/// If a buffer is too short for the stated shape.
#[allow(clippy::too_many_arguments)]
pub fn gemm(
    m: usize,
    k: usize,
    n: usize,
    alpha: f32,
    a: &[f32],
    op_a: Op,
    b: &[f32],
    op_b: Op,
    beta: f32,
    c: &mut [f32],
) {
    assert!(a.len() >= m * k, "gemm: A has {} < {m}x{k}", a.len());
    assert!(b.len() >= k * n, "gemm: B has {} < {k}x{n}", b.len());
    assert!(c.len() >= m * n, "gemm: C has {} < {m}x{n}", c.len());
    GEMM_FLOP.fetch_add(2 * (m * k * n) as u64, Ordering::Relaxed);
    if m == 0 || n == 0 {
        return;
    }
    if m == 1 || n == 1 || k <= 1 {
        // Skinny products (a critic's 1-wide output layer, outer products): plain vectorisable loops,
        // 2-3x matrixmultiply's packed kernel on them. The `gemm` crate's vector paths for them are
        // faster still, but sum in another order; these loops keep earlier trajectories (README-nn).
        skinny(m, k, n, alpha, a, op_a, b, op_b, beta, c);
        return;
    }
    if k == 2 || (op_a == Op::N && op_b == Op::T && m * n <= 256) {
        // The `gemm` crate sends these to its own small-product kernels (k <= 2: outer-product
        // sums; A·Bᵀ with m·n <= 256: dot-product kernels), which sum in another order than its
        // packed kernel and than matrixmultiply. These loops keep the packed kernels' order.
        ordered(m, k, n, alpha, a, op_a, b, op_b, beta, c);
        return;
    }
    // Row-major strides of op(X): stored N is (rows: ld, cols: 1); stored T swaps them.
    let (rsa, csa) = match op_a {
        Op::N => (k as isize, 1),
        Op::T => (1, m as isize),
    };
    let (rsb, csb) = match op_b {
        Op::N => (n as isize, 1),
        Op::T => (1, k as isize),
    };
    // `gemm::gemm` computes `dst = alpha_g * dst + beta_g * lhs * rhs` (the BLAS names swapped) and
    // reads `dst` only when `read_dst` is set; every matrix takes its column stride first.
    let read_c = beta != 0.0;
    // SAFETY: the asserts above guarantee that every index the strides reach, (m-1)*rs + (k-1)*cs etc.,
    // lies inside the slices (A: m*k, B: k*n, C: m*n values, all dimensions >= 1 here); C is uniquely
    // borrowed and does not overlap A or B, which are only read. With `read_c == false` C is only
    // written, so its old contents (even NaN) do not matter.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            n as isize,
            read_c,
            a.as_ptr(),
            csa,
            rsa,
            b.as_ptr(),
            csb,
            rsb,
            beta,
            alpha,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
    if !read_c {
        // An element whose products are all -0 comes out -0 here but +0 from a kernel that adds
        // them to a +0 (matrixmultiply's, `ordered`); + 0.0 maps -0 to +0 and nothing else.
        c[..m * n].iter_mut().for_each(|v| *v += 0.0);
    }
}

/// Depth block of [`ordered`]: the first block gets `beta`, later ones add (as a packed GEMM does).
const ORDERED_KC: usize = 256;

/// [`gemm`] in a packed kernel's arithmetic: each element's products are fused-multiply-added in
/// order of `p` onto +0, per depth block of [`ORDERED_KC`], and the block's sum `s` is stored as
/// `fma(alpha, s, beta * c)` (`+0` for `beta == 0`, without reading `c`). For `k <= 256` this is
/// bit for bit what `gemm::gemm` computes in its packed kernel and what `matrixmultiply::sgemm`
/// computes on an FMA CPU.
#[allow(clippy::too_many_arguments)]
fn ordered(
    m: usize,
    k: usize,
    n: usize,
    alpha: f32,
    a: &[f32],
    op_a: Op,
    b: &[f32],
    op_b: Op,
    beta: f32,
    c: &mut [f32],
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: `ordered_fma` only enables the FMA instructions, which the CPU has (just checked).
        unsafe { ordered_fma(m, k, n, alpha, a, op_a, b, op_b, beta, c) };
        return;
    }
    // `f32::mul_add` is a fused multiply-add on every target (a libm call without FMA hardware), so
    // the result is the same, only slower.
    ordered_body(m, k, n, alpha, a, op_a, b, op_b, beta, c);
}

/// [`ordered_body`] compiled with FMA instructions (`mul_add` becomes `vfmadd`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn ordered_fma(
    m: usize,
    k: usize,
    n: usize,
    alpha: f32,
    a: &[f32],
    op_a: Op,
    b: &[f32],
    op_b: Op,
    beta: f32,
    c: &mut [f32],
) {
    ordered_body(m, k, n, alpha, a, op_a, b, op_b, beta, c);
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn ordered_body(
    m: usize,
    k: usize,
    n: usize,
    alpha: f32,
    a: &[f32],
    op_a: Op,
    b: &[f32],
    op_b: Op,
    beta: f32,
    c: &mut [f32],
) {
    const W: usize = 64;
    let a_at = |i: usize, p: usize| match op_a {
        Op::N => a[i * k + p],
        Op::T => a[p * m + i],
    };
    let mut acc = [0.0f32; W];
    for i in 0..m {
        for j0 in (0..n).step_by(W) {
            let w = W.min(n - j0);
            let c = &mut c[i * n + j0..i * n + j0 + w];
            for p0 in (0..k).step_by(ORDERED_KC) {
                let acc = &mut acc[..w];
                acc.fill(0.0);
                for p in p0..k.min(p0 + ORDERED_KC) {
                    let ap = a_at(i, p);
                    match op_b {
                        Op::N => {
                            let b = &b[p * n + j0..p * n + j0 + w];
                            acc.iter_mut()
                                .zip(b)
                                .for_each(|(s, &bv)| *s = ap.mul_add(bv, *s));
                        }
                        Op::T => acc
                            .iter_mut()
                            .enumerate()
                            .for_each(|(jj, s)| *s = ap.mul_add(b[(j0 + jj) * k + p], *s)),
                    }
                }
                let beta = if p0 == 0 { beta } else { 1.0 };
                if beta == 0.0 {
                    c.iter_mut()
                        .zip(acc.iter())
                        .for_each(|(cv, &s)| *cv = alpha.mul_add(s, 0.0));
                } else {
                    c.iter_mut()
                        .zip(acc.iter())
                        .for_each(|(cv, &s)| *cv = alpha.mul_add(s, beta * *cv));
                }
            }
        }
    }
}

/// [`gemm`] for `m == 1`, `n == 1` or `k <= 1`, with a fixed summation order.
#[allow(clippy::too_many_arguments)]
fn skinny(
    m: usize,
    k: usize,
    n: usize,
    alpha: f32,
    a: &[f32],
    op_a: Op,
    b: &[f32],
    op_b: Op,
    beta: f32,
    c: &mut [f32],
) {
    let c = &mut c[..m * n];
    if beta == 0.0 {
        c.fill(0.0);
    } else if beta != 1.0 {
        c.iter_mut().for_each(|v| *v *= beta);
    }
    if k == 0 {
        return;
    }
    if k == 1 {
        // Outer product: op(A) is the m-vector a, op(B) the n-vector b, whatever the transposition.
        for (i, row) in c.chunks_exact_mut(n).enumerate() {
            axpy(alpha * a[i], &b[..n], row);
        }
    } else if n == 1 {
        // op(B) is the k-vector b either way.
        let b = &b[..k];
        match op_a {
            Op::N => {
                for (i, ci) in c.iter_mut().enumerate() {
                    *ci += alpha * dot(&a[i * k..(i + 1) * k], b);
                }
            }
            Op::T => {
                for (p, &bp) in b.iter().enumerate() {
                    axpy(alpha * bp, &a[p * m..(p + 1) * m], c);
                }
            }
        }
    } else {
        // m == 1: op(A) is the k-vector a either way.
        let a = &a[..k];
        match op_b {
            Op::N => {
                for (p, &ap) in a.iter().enumerate() {
                    axpy(alpha * ap, &b[p * n..(p + 1) * n], c);
                }
            }
            Op::T => {
                for (j, cj) in c.iter_mut().enumerate() {
                    *cj += alpha * dot(&b[j * k..(j + 1) * k], a);
                }
            }
        }
    }
}

/// `y += alpha * x`.
fn axpy(alpha: f32, x: &[f32], y: &mut [f32]) {
    y.iter_mut().zip(x).for_each(|(y, &x)| *y += alpha * x);
}

/// Dot product with eight running sums, so the compiler can keep them in one vector register.
fn dot(x: &[f32], y: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let (xc, yc) = (x.chunks_exact(8), y.chunks_exact(8));
    let tail: f32 = xc
        .remainder()
        .iter()
        .zip(yc.remainder())
        .map(|(a, b)| a * b)
        .sum();
    for (xs, ys) in xc.zip(yc) {
        for l in 0..8 {
            acc[l] += xs[l] * ys[l];
        }
    }
    let pairs = [
        acc[0] + acc[4],
        acc[1] + acc[5],
        acc[2] + acc[6],
        acc[3] + acc[7],
    ];
    (pairs[0] + pairs[2]) + (pairs[1] + pairs[3]) + tail
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Element `(r, c)` of `op(x)`, an `rows × cols` matrix stored row-major as `x` or `xᵀ`.
    fn elem(x: &[f32], op: Op, rows: usize, cols: usize, r: usize, c: usize) -> f32 {
        match op {
            Op::N => x[r * cols + c],
            Op::T => x[c * rows + r],
        }
    }

    fn naive(m: usize, k: usize, n: usize, a: &[f32], ta: Op, b: &[f32], tb: Op) -> Vec<f32> {
        let mut c = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                let mut s = 0.0f64;
                for p in 0..k {
                    let (av, bv) = (elem(a, ta, m, k, i, p), elem(b, tb, k, n, p, j));
                    s += f64::from(av) * f64::from(bv);
                }
                c[i * n + j] = s as f32;
            }
        }
        c
    }

    #[test]
    fn gemm_matches_naive_for_every_transpose_and_shape() {
        for (m, k, n) in [
            (5, 7, 3),
            (1, 19, 6),
            (6, 19, 1),
            (5, 1, 4),
            (1, 1, 1),
            (9, 0, 2),
            // k = 2, and m * n <= 256 (small-product paths inside the `gemm` crate).
            (3, 2, 5),
            (4, 9, 6),
            // Register-tile edges, and k beyond one depth block (matrixmultiply: 256, gemm: 512).
            (17, 33, 9),
            (70, 300, 40),
            (24, 600, 20),
        ] {
            check_gemm(m, k, n);
        }
    }

    fn check_gemm(m: usize, k: usize, n: usize) {
        let a: Vec<f32> = (0..m * k).map(|i| (i as f32 * 0.37).sin()).collect();
        let b: Vec<f32> = (0..k * n).map(|i| (i as f32 * 0.91).cos()).collect();
        for ta in [Op::N, Op::T] {
            for tb in [Op::N, Op::T] {
                let want = naive(m, k, n, &a, ta, &b, tb);
                let mut c = vec![f32::NAN; m * n];
                gemm(m, k, n, 1.0, &a, ta, &b, tb, 0.0, &mut c);
                for (x, y) in c.iter().zip(&want) {
                    assert!(
                        (x - y).abs() < 1e-5 * (k as f32).max(1.0),
                        "{m}x{k}x{n} {ta:?}{tb:?}: {x} vs {y}"
                    );
                }
                // beta = 1 accumulates.
                gemm(m, k, n, 1.0, &a, ta, &b, tb, 1.0, &mut c);
                for (x, y) in c.iter().zip(&want) {
                    assert!(
                        (x - 2.0 * y).abs() < 1e-5 * (k as f32).max(1.0),
                        "{m}x{k}x{n} {ta:?}{tb:?} beta 1"
                    );
                }
                // Any alpha and beta: 0.5 * y - 0.25 * 2y = 0.
                gemm(m, k, n, 0.5, &a, ta, &b, tb, -0.25, &mut c);
                for x in &c {
                    assert!(
                        x.abs() < 2e-5 * (k as f32).max(1.0),
                        "{m}x{k}x{n} {ta:?}{tb:?} alpha 0.5 beta -0.25: {x}"
                    );
                }
                // alpha = 0 scales C by beta (and must not read A or B into it).
                c.copy_from_slice(&want);
                gemm(m, k, n, 0.0, &a, ta, &b, tb, 3.0, &mut c);
                for (x, y) in c.iter().zip(&want) {
                    assert_eq!(*x, 3.0 * y, "{m}x{k}x{n} {ta:?}{tb:?} alpha 0");
                }
            }
        }
    }

    /// Each element's products fused-multiply-added in order onto +0, then `fma(alpha, s, beta c)`.
    #[allow(clippy::too_many_arguments)]
    fn sequential_fma(
        m: usize,
        k: usize,
        n: usize,
        alpha: f32,
        a: &[f32],
        ta: Op,
        b: &[f32],
        tb: Op,
        beta: f32,
        c: &mut [f32],
    ) {
        for i in 0..m {
            for j in 0..n {
                let mut s = 0.0f32;
                for p in 0..k {
                    s = elem(a, ta, m, k, i, p).mul_add(elem(b, tb, k, n, p, j), s);
                }
                let old = if beta == 0.0 {
                    0.0
                } else {
                    beta * c[i * n + j]
                };
                c[i * n + j] = alpha.mul_add(s, old);
            }
        }
    }

    /// The trainer's results must not depend on which kernel a shape takes: for k <= 256 every
    /// product with m, n >= 2 and k >= 2 (the packed kernel and `ordered`) is bit-identical to the
    /// in-order FMA sum, which is also what matrixmultiply computed before the switch to `gemm`.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn gemm_is_the_in_order_fma_sum_for_k_up_to_256() {
        if !std::arch::is_x86_feature_detected!("fma") {
            return;
        }
        for (m, k, n) in [
            (2, 2, 64),
            (128, 2, 64),
            (128, 64, 2),
            (6, 64, 10),
            (16, 5, 16),
            (17, 33, 9),
            (64, 128, 64),
            (128, 64, 64),
            (70, 256, 40),
            (256, 30, 256),
        ] {
            let a: Vec<f32> = (0..m * k).map(|i| (i as f32 * 0.37).sin()).collect();
            let b: Vec<f32> = (0..k * n).map(|i| (i as f32 * 0.91).cos()).collect();
            let c0: Vec<f32> = (0..m * n).map(|i| (i as f32 * 0.13).sin()).collect();
            for ta in [Op::N, Op::T] {
                for tb in [Op::N, Op::T] {
                    for beta in [0.0, 1.0] {
                        let (mut got, mut want) = (c0.clone(), c0.clone());
                        gemm(m, k, n, 1.0, &a, ta, &b, tb, beta, &mut got);
                        sequential_fma(m, k, n, 1.0, &a, ta, &b, tb, beta, &mut want);
                        let same = got
                            .iter()
                            .zip(&want)
                            .all(|(x, y)| x.to_bits() == y.to_bits());
                        assert!(same, "{m}x{k}x{n} {ta:?}{tb:?} beta {beta}");
                    }
                }
            }
        }
        // All products -0 gives +0 (as matrixmultiply did), on either path.
        let a = vec![-0.0f32; 8 * 8];
        let b = vec![1.0f32; 8 * 8];
        for (m, k, n) in [(8, 8, 8), (8, 2, 8)] {
            let mut c = vec![f32::NAN; m * n];
            gemm(m, k, n, 1.0, &a, Op::N, &b, Op::N, 0.0, &mut c);
            assert!(c.iter().all(|v| v.to_bits() == 0), "{m}x{k}x{n}: {c:?}");
        }
    }

    #[test]
    fn hcat_and_columns_round_trip() {
        let a = Matrix::from_rows(&[[1.0, 2.0], [3.0, 4.0]]);
        let b = Matrix::from_rows(&[[5.0], [6.0]]);
        let mut c = Matrix::default();
        c.hcat_into(&a, &b);
        assert_eq!(c.as_slice(), &[1.0, 2.0, 5.0, 3.0, 4.0, 6.0]);
        let mut back = Matrix::default();
        c.columns_into(2, 1, &mut back);
        assert_eq!(back, b);
        c.columns_into(0, 2, &mut back);
        assert_eq!(back, a);
    }

    #[test]
    #[should_panic(expected = "do not make")]
    fn from_vec_rejects_wrong_length() {
        let _ = Matrix::from_vec(2, 2, vec![0.0; 3]);
    }
}
