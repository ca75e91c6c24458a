//! The weight gradient of a dense convolution, `dW (m x n) = dY (m x k) . B^T`, where `B`
//! (`n x k`) is the input (1x1 filters) or its im2col matrix: both operands are stored with the
//! reduction dimension (the output pixels) contiguous. A general GEMM (`matrixmultiply`) must
//! repack both into its panel layouts, which for the early layers' few channels and tens of
//! thousands of pixels costs as much as the product (11-17 GFLOP/s measured on a Skylake-class
//! Xeon for 32-64 channels over 6400-25600 pixels). Dot products over the contiguous rows need
//! no packing: 4 x 4 blocks of AVX-512 accumulators load 8 vectors per 16 FMAs (20-28 GFLOP/s
//! on the same shapes). Short reductions (the deep layers' 10x10 and 20x20 maps) stay on
//! `matrixmultiply`, which is faster there.

/// Reductions at least this long take the dot-product kernel.
const MIN_DOT_LEN: usize = 1024;

/// `c (m x n, row-major) = a (m x k, row-major) . b^T` with `b` `n x k`, row-major.
pub(super) fn gemm_nt(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], c: &mut [f32]) {
    assert!(a.len() >= m * k && b.len() >= n * k && c.len() >= m * n);
    #[cfg(target_arch = "x86_64")]
    if k >= MIN_DOT_LEN && crate::nn::ops::avx512_allowed() {
        // SAFETY: the CPU has AVX-512F (checked just above); the assert bounds every access.
        unsafe { avx512::gemm_nt(m, k, n, a, b, c) };
        return;
    }
    super::conv_grad::gemm(m, k, n, a, (k, 1), b, (1, k), 0.0, c);
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    /// Rows of `a` and of `b` per register block (16 accumulators).
    const R: usize = 4;
    /// Reduction chunk: a block's 8 rows of it (64 KiB) stay in L2 while the block runs.
    const KC: usize = 2048;

    /// Dot products of rows `a[i0..i0 + MR]` with rows `b[j0..j0 + NR]` over `[p0, p1)`
    /// (a multiple of 16 long), added to `c`.
    #[inline(always)]
    unsafe fn block<const MR: usize, const NR: usize>(
        a: *const f32,
        b: *const f32,
        k: usize,
        (p0, p1): (usize, usize),
        c: *mut f32,
        n: usize,
    ) {
        let mut acc = [[_mm512_setzero_ps(); NR]; MR];
        let mut p = p0;
        while p < p1 {
            let av: [__m512; MR] = std::array::from_fn(|r| _mm512_loadu_ps(a.add(r * k + p)));
            let bv: [__m512; NR] = std::array::from_fn(|s| _mm512_loadu_ps(b.add(s * k + p)));
            for r in 0..MR {
                for s in 0..NR {
                    acc[r][s] = _mm512_fmadd_ps(av[r], bv[s], acc[r][s]);
                }
            }
            p += 16;
        }
        for (r, row) in acc.iter().enumerate() {
            for (s, &v) in row.iter().enumerate() {
                *c.add(r * n + s) += _mm512_reduce_add_ps(v);
            }
        }
    }

    /// The blocks of rows `i0..i0 + MR` (MR of them) against every column block.
    #[inline(always)]
    unsafe fn row_blocks<const MR: usize>(
        k: usize,
        n: usize,
        a: *const f32,
        b: *const f32,
        span: (usize, usize),
        c: *mut f32,
    ) {
        let mut j = 0;
        while j + R <= n {
            block::<MR, R>(a, b.add(j * k), k, span, c.add(j), n);
            j += R;
        }
        while j < n {
            block::<MR, 1>(a, b.add(j * k), k, span, c.add(j), n);
            j += 1;
        }
    }

    /// See [`super::gemm_nt`]; the caller checked AVX-512F and the lengths.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn gemm_nt(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], c: &mut [f32]) {
        c[..m * n].fill(0.0);
        let body = k / 16 * 16;
        let (a, b, cp) = (a.as_ptr(), b.as_ptr(), c.as_mut_ptr());
        let mut p0 = 0;
        while p0 < body {
            let span = (p0, (p0 + KC).min(body));
            let mut i = 0;
            while i + R <= m {
                row_blocks::<R>(k, n, a.add(i * k), b, span, cp.add(i * n));
                i += R;
            }
            while i < m {
                row_blocks::<1>(k, n, a.add(i * k), b, span, cp.add(i * n));
                i += 1;
            }
            p0 = span.1;
        }
        if body < k {
            for i in 0..m {
                for j in 0..n {
                    let tail: f32 = (body..k).map(|p| *a.add(i * k + p) * *b.add(j * k + p)).sum();
                    *cp.add(i * n + j) += tail;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference(m: usize, k: usize, n: usize, a: &[f32], b: &[f32]) -> Vec<f64> {
        let mut c = vec![0.0f64; m * n];
        for i in 0..m {
            for j in 0..n {
                c[i * n + j] = (0..k).map(|p| a[i * k + p] as f64 * b[j * k + p] as f64).sum();
            }
        }
        c
    }

    /// Both kernels (short and long reductions) on shapes with row, column and reduction
    /// remainders, against a float64 product.
    #[test]
    fn gemm_nt_equals_the_plain_product() {
        for (m, k, n) in [
            (5, 1030, 7),
            (8, 2100, 4),
            (3, 4111, 9),
            (6, 100, 5),
            (1, 1024, 1),
            (4, 17, 4),
        ] {
            let a: Vec<f32> = (0..m * k).map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5).collect();
            let b: Vec<f32> = (0..n * k).map(|i| ((i * 104729) % 997) as f32 / 997.0 - 0.5).collect();
            let mut c = vec![f32::NAN; m * n];
            gemm_nt(m, k, n, &a, &b, &mut c);
            let want = reference(m, k, n, &a, &b);
            for (i, (&got, &w)) in c.iter().zip(&want).enumerate() {
                assert!(
                    (got as f64 - w).abs() < 1e-4 * (k as f64).sqrt(),
                    "m{m} k{k} n{n} at {i}: {got} vs {w}"
                );
            }
        }
    }
}
