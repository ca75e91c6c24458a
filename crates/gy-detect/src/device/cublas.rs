//! The cuBLAS side of [`super`]: a device, its stream and a cuBLAS handle, and batches of
//! row-major products of host matrices (copied to the device, multiplied, copied back).

use super::layout::{Batched, Products};
use super::DeviceError;
use cudarc::cublas::{sys::cublasOperation_t, CudaBlas, Gemm, GemmConfig, StridedBatchedConfig};
use cudarc::driver::{CudaContext, CudaStream};
use std::sync::Arc;

fn cuda<E: std::fmt::Debug>(e: E) -> DeviceError {
    DeviceError::Cuda(format!("{e:?}"))
}

/// One GPU, its default stream and a cuBLAS handle on it.
pub struct Gpu {
    _context: Arc<CudaContext>,
    stream: Arc<CudaStream>,
    blas: CudaBlas,
    name: String,
}

fn int(v: usize, what: &str) -> Result<i32, DeviceError> {
    i32::try_from(v).map_err(|_| DeviceError::Cuda(format!("{what} {v} exceeds cuBLAS's 32-bit sizes")))
}

impl Gpu {
    /// Open GPU `ordinal`. The libraries are looked for first: cudarc panics where they are
    /// missing, and a machine without a GPU must get an error.
    pub fn open(ordinal: usize) -> Result<Gpu, DeviceError> {
        // SAFETY: both only try to load the shared libraries by name.
        if !unsafe { cudarc::driver::sys::is_culib_present() } {
            return Err(DeviceError::LibraryMissing("the CUDA driver library (libcuda.so)"));
        }
        if !unsafe { cudarc::cublas::sys::is_culib_present() } {
            return Err(DeviceError::LibraryMissing("cuBLAS (libcublas.so)"));
        }
        let context = CudaContext::new(ordinal).map_err(cuda)?;
        let stream = context.default_stream();
        let blas = CudaBlas::new(stream.clone()).map_err(cuda)?;
        let name = context.name().map_err(cuda)?;
        Ok(Gpu {
            _context: context,
            stream,
            blas,
            name,
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }
}

impl Products for Gpu {
    fn products(&self, job: &Batched, a: &[f32], b: &[f32], c: &mut [f32]) -> Result<(), DeviceError> {
        if !job.fits(a, b, c)? {
            return Ok(());
        }
        let p = job.product;
        let (a_len, b_len, c_len) = (p.m * p.k, p.k * p.n, p.m * p.n);
        let call = p.col_major();
        let op = |t: bool| {
            if t {
                cublasOperation_t::CUBLAS_OP_T
            } else {
                cublasOperation_t::CUBLAS_OP_N
            }
        };
        let gemm = GemmConfig {
            transa: op(call.trans_a),
            transb: op(call.trans_b),
            m: int(call.m, "m")?,
            n: int(call.n, "n")?,
            k: int(call.k, "k")?,
            alpha: 1.0f32,
            lda: int(call.lda, "lda")?,
            ldb: int(call.ldb, "ldb")?,
            beta: if job.accumulate { 1.0 } else { 0.0 },
            ldc: int(call.ldc, "ldc")?,
        };
        let da = self.stream.clone_htod(a).map_err(cuda)?;
        let db = self.stream.clone_htod(b).map_err(cuda)?;
        let mut dc = if job.accumulate {
            self.stream.clone_htod(c).map_err(cuda)?
        } else {
            self.stream.alloc_zeros::<f32>(c.len()).map_err(cuda)?
        };
        // The column-major call's first operand is the row-major B (see `layout`).
        if job.accumulate {
            // One product after another into the same C: a fixed order of summation, so a
            // step gives the same weights gradient every time.
            for i in 0..job.count {
                let bv = db.slice(i * job.stride_b..i * job.stride_b + b_len);
                let av = da.slice(i * job.stride_a..i * job.stride_a + a_len);
                // SAFETY: the views hold the operands' extents checked above; C is m x n.
                unsafe { self.blas.gemm(gemm, &bv, &av, &mut dc) }.map_err(cuda)?;
            }
        } else {
            let cfg = StridedBatchedConfig {
                gemm,
                batch_size: int(job.count, "batch")?,
                stride_a: job.stride_b as i64,
                stride_b: job.stride_a as i64,
                stride_c: c_len as i64,
            };
            // SAFETY: every product's operands and output lie inside the slices (checked above).
            unsafe { self.blas.gemm_strided_batched(cfg, &db, &da, &mut dc) }.map_err(cuda)?;
        }
        let out = self.stream.clone_dtoh(&dc).map_err(cuda)?;
        self.stream.synchronize().map_err(cuda)?;
        c.copy_from_slice(&out);
        Ok(())
    }
}
