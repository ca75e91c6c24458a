//! Row-major products as the column-major calls BLAS libraries (cuBLAS) take.
//!
//! The network's tensors are row-major (NCHW). A row-major `m x n` matrix is the same memory
//! as a column-major `n x m` one (its transpose), so `C = op(A) . op(B)` is computed as
//! `C^T = op(B)^T . op(A)^T`: the operands swap places and keep their transpose flags, and the
//! leading dimensions are the row strides of the stored matrices. Kept apart from the CUDA
//! code (which only builds with `--features cuda`) so that this mapping, where such backends
//! usually go wrong, is tested on every machine.

/// A row-major product `C (m x n) = op(A) . op(B) + beta C` of contiguous matrices: `A` is
/// stored `m x k` (or `k x m` with `trans_a`), `B` `k x n` (or `n x k` with `trans_b`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RowMajor {
    pub trans_a: bool,
    pub trans_b: bool,
    pub m: usize,
    pub n: usize,
    pub k: usize,
}

/// The column-major call: `C' (m x n) = op(A') . op(B')` with `A'` the row-major `B`'s memory
/// and `B'` the row-major `A`'s.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ColMajor {
    pub trans_a: bool,
    pub trans_b: bool,
    pub m: usize,
    pub n: usize,
    pub k: usize,
    pub lda: usize,
    pub ldb: usize,
    pub ldc: usize,
}

impl RowMajor {
    /// Row stride of the stored `A`.
    pub fn lda(&self) -> usize {
        if self.trans_a {
            self.m
        } else {
            self.k
        }
    }

    /// Row stride of the stored `B`.
    pub fn ldb(&self) -> usize {
        if self.trans_b {
            self.k
        } else {
            self.n
        }
    }

    /// The column-major call computing this product; its first operand is `B`'s memory.
    pub fn col_major(&self) -> ColMajor {
        ColMajor {
            trans_a: self.trans_b,
            trans_b: self.trans_a,
            m: self.n,
            n: self.m,
            k: self.k,
            lda: self.ldb(),
            ldb: self.lda(),
            ldc: self.n,
        }
    }
}

/// `count` row-major products `C_i = op(A_i) . op(B_i)` with `A_i` at `i * stride_a` of the
/// `A` slice (0: one `A` for all) and `B_i` at `i * stride_b`; with `accumulate` their sum is
/// added to one `C`, else each `C_i` is written at `i * m * n`.
#[derive(Debug, Clone, Copy)]
pub struct Batched {
    pub product: RowMajor,
    pub count: usize,
    pub stride_a: usize,
    pub stride_b: usize,
    pub accumulate: bool,
}

impl Batched {
    /// Whether there is work (`Ok(false)`: none), or an error where the operands do not fit
    /// their slices.
    pub fn fits(&self, a: &[f32], b: &[f32], c: &[f32]) -> Result<bool, super::DeviceError> {
        let p = self.product;
        let (a_len, b_len, c_len) = (p.m * p.k, p.k * p.n, p.m * p.n);
        if self.count == 0 || c_len == 0 {
            return Ok(false);
        }
        let last = self.count - 1;
        let want_c = if self.accumulate { c_len } else { self.count * c_len };
        if a.len() < last * self.stride_a + a_len || b.len() < last * self.stride_b + b_len || c.len() != want_c {
            return Err(super::DeviceError::Cuda(format!(
                "operands of {} {:?} products do not fit their slices ({}, {}, {})",
                self.count,
                p,
                a.len(),
                b.len(),
                c.len()
            )));
        }
        Ok(true)
    }
}

/// A device that runs [`Batched`] products of host matrices.
pub trait Products {
    fn products(&self, job: &Batched, a: &[f32], b: &[f32], c: &mut [f32]) -> Result<(), super::DeviceError>;
}

/// BLAS's column-major `sgemm` as its reference implementation defines it (what cuBLAS
/// computes from the same arguments), on the CPU in f64.
#[cfg(test)]
pub(crate) fn sgemm_col_major(call: &ColMajor, a: &[f32], b: &[f32], beta: f32, c: &mut [f32]) {
    for j in 0..call.n {
        for i in 0..call.m {
            let mut s = 0.0f64;
            for p in 0..call.k {
                let av = if call.trans_a {
                    a[p + i * call.lda]
                } else {
                    a[i + p * call.lda]
                };
                let bv = if call.trans_b {
                    b[j + p * call.ldb]
                } else {
                    b[p + j * call.ldb]
                };
                s += av as f64 * bv as f64;
            }
            let ci = &mut c[i + j * call.ldc];
            *ci = s as f32 + beta * *ci;
        }
    }
}

/// [`Products`] as the cuBLAS device computes them (operands swapped into the column-major
/// call, one strided product after another), on the CPU: the GPU path's layer code is tested
/// with it on machines without a GPU.
#[cfg(test)]
pub(crate) struct EmulatedBlas;

#[cfg(test)]
impl Products for EmulatedBlas {
    fn products(&self, job: &Batched, a: &[f32], b: &[f32], c: &mut [f32]) -> Result<(), super::DeviceError> {
        if !job.fits(a, b, c)? {
            return Ok(());
        }
        let call = job.product.col_major();
        let c_len = job.product.m * job.product.n;
        for i in 0..job.count {
            let (bi, ai) = (&b[i * job.stride_b..], &a[i * job.stride_a..]);
            if job.accumulate {
                sgemm_col_major(&call, bi, ai, 1.0, c);
            } else {
                sgemm_col_major(&call, bi, ai, 0.0, &mut c[i * c_len..][..c_len]);
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The row-major product written out.
    fn product(p: &RowMajor, a: &[f32], b: &[f32]) -> Vec<f32> {
        let mut c = vec![0.0f32; p.m * p.n];
        for i in 0..p.m {
            for j in 0..p.n {
                c[i * p.n + j] = (0..p.k)
                    .map(|q| {
                        let av = if p.trans_a { a[q * p.m + i] } else { a[i * p.k + q] };
                        let bv = if p.trans_b { b[j * p.k + q] } else { b[q * p.n + j] };
                        av as f64 * bv as f64
                    })
                    .sum::<f64>() as f32;
            }
        }
        c
    }

    #[test]
    fn every_transpose_combination_maps_to_the_same_product() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for (m, n, k) in [(3, 5, 7), (1, 9, 4), (8, 1, 2), (6, 6, 1)] {
            for trans_a in [false, true] {
                for trans_b in [false, true] {
                    let p = RowMajor {
                        trans_a,
                        trans_b,
                        m,
                        n,
                        k,
                    };
                    let a: Vec<f32> = (0..m * k).map(|_| rng.gen_range(-1.0..1.0)).collect();
                    let b: Vec<f32> = (0..k * n).map(|_| rng.gen_range(-1.0..1.0)).collect();
                    let c0: Vec<f32> = (0..m * n).map(|_| rng.gen_range(-1.0..1.0)).collect();
                    let want: Vec<f32> = product(&p, &a, &b).iter().zip(&c0).map(|(x, y)| x + 0.5 * y).collect();
                    let mut got = c0.clone();
                    // The swap: the column-major call's first operand is B.
                    sgemm_col_major(&p.col_major(), &b, &a, 0.5, &mut got);
                    for (g, w) in got.iter().zip(&want) {
                        assert!((g - w).abs() < 1e-5, "{p:?}: {g} vs {w}");
                    }
                }
            }
        }
    }

    #[test]
    fn the_convolution_products_have_the_expected_strides() {
        // Forward Y (c2 x n) = W (c2 x kd) . B (kd x n); weight gradient dW (c2 x kd) =
        // dY (c2 x n) . B^T; input gradient dB (kd x n) = W^T . dY.
        let (c2, kd, n) = (16, 27, 100);
        let fwd = RowMajor {
            trans_a: false,
            trans_b: false,
            m: c2,
            n,
            k: kd,
        }
        .col_major();
        assert_eq!((fwd.m, fwd.n, fwd.k, fwd.lda, fwd.ldb, fwd.ldc), (n, c2, kd, n, kd, n));
        let dw = RowMajor {
            trans_a: false,
            trans_b: true,
            m: c2,
            n: kd,
            k: n,
        }
        .col_major();
        assert_eq!(
            (dw.trans_a, dw.trans_b, dw.lda, dw.ldb, dw.ldc),
            (true, false, n, n, kd)
        );
        let db = RowMajor {
            trans_a: true,
            trans_b: false,
            m: kd,
            n,
            k: c2,
        }
        .col_major();
        assert_eq!(
            (db.trans_a, db.trans_b, db.lda, db.ldb, db.ldc),
            (false, true, n, kd, n)
        );
    }
}
