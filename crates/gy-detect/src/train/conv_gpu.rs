//! Dense convolutions of a training step as cuBLAS products (`--features cuda`, `gyslam train
//! --device cuda`): per layer, the batch's im2col matrices are built on the CPU (in parallel),
//! multiplied on the GPU and, for the input gradient, folded back by col2im on the CPU.
//! [`super::conv_grad`] calls these first and computes on the CPU where they return `None`
//! (no GPU selected, a grouped or depthwise filter, or a device error). The layer code is
//! generic over the device ([`Products`]), so tests run it on machines without a GPU against
//! a CPU emulation of cuBLAS.

use super::conv_grad::{col2im, im2col, ConvGeom};
use super::graph::Batch;
use crate::device::{Batched, DeviceError, Products, RowMajor};
use rayon::prelude::*;

/// Floats of im2col matrices copied to the device at once (256 MiB): the batch goes in chunks
/// of images below it. (The tests' limit splits their small batches into chunks of one, two
/// and three images.)
const CHUNK_FLOATS: usize = if cfg!(test) { 200_000 } else { 64 << 20 };

#[cfg(feature = "cuda")]
fn on_gpu(geom: &ConvGeom) -> bool {
    geom.g == 1
}

/// Images per chunk for a `kd x n` matrix each.
fn chunk_images(geom: &ConvGeom, n_images: usize) -> usize {
    let per = geom.kdim() * geom.ho() * geom.wo();
    (CHUNK_FLOATS / per.max(1)).clamp(1, n_images.max(1))
}

/// The im2col matrices of images `range` of `x` (`kd x n` each), or the images themselves for
/// 1x1 filters.
fn columns<'a>(x: &'a Batch, range: std::ops::Range<usize>, geom: &ConvGeom, buf: &'a mut Vec<f32>) -> &'a [f32] {
    let in_len = x.c * x.h * x.w;
    if geom.pointwise() {
        return &x.data[range.start * in_len..range.end * in_len];
    }
    let per = geom.kdim() * geom.ho() * geom.wo();
    buf.resize(range.len() * per, 0.0);
    buf.par_chunks_mut(per)
        .zip(range)
        .for_each(|(col, i)| im2col(&x.data[i * in_len..][..in_len], geom.c1, geom, col));
    buf
}

/// [`super::conv_grad::forward`] on the GPU.
#[cfg(feature = "cuda")]
pub(super) fn forward(x: &Batch, w: &[f32], bias: Option<&[f32]>, geom: &ConvGeom) -> Option<Batch> {
    if !on_gpu(geom) {
        return None;
    }
    crate::device::with_gpu(|gpu| forward_on(gpu, x, w, bias, geom))
}

/// [`super::conv_grad::backward`] on the GPU.
#[cfg(feature = "cuda")]
pub(super) fn backward(x: &Batch, w: &[f32], dy: &Batch, geom: &ConvGeom, need_dx: bool) -> Option<Gradients> {
    if !on_gpu(geom) {
        return None;
    }
    crate::device::with_gpu(|gpu| backward_on(gpu, x, w, dy, geom, need_dx))
}

/// The forward pass with `gpu`'s products.
fn forward_on<P: Products>(
    gpu: &P,
    x: &Batch,
    w: &[f32],
    bias: Option<&[f32]>,
    geom: &ConvGeom,
) -> Result<Batch, DeviceError> {
    let (kd, n) = (geom.kdim(), geom.ho() * geom.wo());
    let mut y = Batch::zeros(x.n, geom.c2, geom.ho(), geom.wo());
    let step = chunk_images(geom, x.n);
    let mut buf = Vec::new();
    for start in (0..x.n).step_by(step) {
        let end = (start + step).min(x.n);
        let b = columns(x, start..end, geom, &mut buf);
        let job = Batched {
            product: RowMajor {
                trans_a: false,
                trans_b: false,
                m: geom.c2,
                n,
                k: kd,
            },
            count: end - start,
            stride_a: 0,
            stride_b: kd * n,
            accumulate: false,
        };
        gpu.products(&job, w, b, &mut y.data[start * geom.c2 * n..end * geom.c2 * n])?;
    }
    if let Some(bias) = bias {
        y.data.par_chunks_mut(n).enumerate().for_each(|(p, plane)| {
            let b = bias[p % geom.c2];
            plane.iter_mut().for_each(|v| *v += b);
        });
    }
    Ok(y)
}

/// Output of [`super::conv_grad::backward`]: `dx` (when asked), `dw`, `dbias`.
pub(super) type Gradients = (Option<Batch>, Vec<f32>, Vec<f32>);

/// The gradients with `gpu`'s products.
fn backward_on<P: Products>(
    gpu: &P,
    x: &Batch,
    w: &[f32],
    dy: &Batch,
    geom: &ConvGeom,
    need_dx: bool,
) -> Result<Gradients, DeviceError> {
    let (kd, n) = (geom.kdim(), geom.ho() * geom.wo());
    let in_len = x.c * x.h * x.w;
    let out_len = geom.c2 * n;
    let mut dw = vec![0.0f32; geom.c2 * kd];
    let mut dx = need_dx.then(|| Batch::zeros(x.n, x.c, x.h, x.w));
    let step = chunk_images(geom, x.n);
    let (mut buf, mut dcol) = (Vec::new(), Vec::new());
    for start in (0..x.n).step_by(step) {
        let end = (start + step).min(x.n);
        let count = end - start;
        let gy = &dy.data[start * out_len..end * out_len];
        let b = columns(x, start..end, geom, &mut buf);
        // dW (c2 x kd) += dY_i (c2 x n) . B_i^T, image after image.
        let weight = Batched {
            product: RowMajor {
                trans_a: false,
                trans_b: true,
                m: geom.c2,
                n: kd,
                k: n,
            },
            count,
            stride_a: out_len,
            stride_b: kd * n,
            accumulate: true,
        };
        gpu.products(&weight, gy, b, &mut dw)?;
        let Some(dx) = dx.as_mut() else { continue };
        // dB_i (kd x n) = W^T (kd x c2) . dY_i (c2 x n).
        let input = Batched {
            product: RowMajor {
                trans_a: true,
                trans_b: false,
                m: kd,
                n,
                k: geom.c2,
            },
            count,
            stride_a: 0,
            stride_b: out_len,
            accumulate: false,
        };
        let dst = &mut dx.data[start * in_len..end * in_len];
        if geom.pointwise() {
            gpu.products(&input, w, gy, dst)?;
        } else {
            dcol.resize(count * kd * n, 0.0);
            gpu.products(&input, w, gy, &mut dcol)?;
            dst.par_chunks_mut(in_len)
                .zip(dcol.par_chunks(kd * n))
                .for_each(|(d, col)| col2im(col, geom.c1, geom, d));
        }
    }
    // Bias gradients as the CPU path sums them: per image, then in image order.
    let mut dbias = vec![0.0f32; geom.c2];
    for g in dy.data.chunks(out_len) {
        for (db, plane) in dbias.iter_mut().zip(g.chunks(n)) {
            *db += plane.iter().sum::<f32>();
        }
    }
    Ok((dx, dw, dbias))
}

#[cfg(test)]
mod tests {
    use super::super::conv_grad::{backward_cpu, forward_cpu};
    use super::*;
    use crate::device::layout::EmulatedBlas;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn max_error(a: &[f32], b: &[f32]) -> f32 {
        a.iter()
            .zip(b)
            .fold(0.0f32, |m, (x, y)| m.max((x - y).abs() / (1.0 + y.abs())))
    }

    /// The layer code on `gpu` against the CPU path, on dense filters of the network's kinds
    /// (the stem's 6x6 stride 2, 1x1, 3x3 stride 1 and 2) and a chunk limit that splits the batch.
    fn compare<P: Products>(gpu: &P) {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut rnd = move || rng.gen::<f32>() - 0.5;
        for (c1, c2, k, s, p, h, w) in [
            (3, 16, 6, 2, 2, 64, 48),
            (16, 32, 1, 1, 0, 20, 18),
            (8, 12, 3, 1, 1, 9, 7),
            (32, 64, 3, 2, 1, 40, 40),
        ] {
            let geom = ConvGeom {
                c1,
                c2,
                k,
                s,
                p,
                g: 1,
                h,
                w,
            };
            let n = 3;
            let x = Batch {
                data: (0..n * c1 * h * w).map(|_| rnd()).collect(),
                ..Batch::zeros(n, c1, h, w)
            };
            let wt: Vec<f32> = (0..c2 * c1 * k * k).map(|_| rnd()).collect();
            let b: Vec<f32> = (0..c2).map(|_| rnd()).collect();
            let dy = Batch {
                data: (0..n * c2 * geom.ho() * geom.wo()).map(|_| rnd()).collect(),
                ..Batch::zeros(n, c2, geom.ho(), geom.wo())
            };
            let what = format!("{c1}->{c2} k{k} s{s}");
            let y = forward_on(gpu, &x, &wt, Some(&b), &geom).unwrap();
            assert!(
                max_error(&y.data, &forward_cpu(&x, &wt, Some(&b), &geom).data) < 1e-4,
                "y {what}"
            );
            let (dx, dw, db) = backward_on(gpu, &x, &wt, &dy, &geom, true).unwrap();
            let (cdx, cdw, cdb) = backward_cpu(&x, &wt, &dy, &geom, true);
            assert!(max_error(&dx.unwrap().data, &cdx.unwrap().data) < 1e-4, "dx {what}");
            assert!(max_error(&dw, &cdw) < 1e-4, "dw {what}");
            assert!(max_error(&db, &cdb) < 1e-4, "dbias {what}");
            let (none, dw2, _) = backward_on(gpu, &x, &wt, &dy, &geom, false).unwrap();
            assert!(none.is_none() && dw2 == dw, "without dx {what}");
        }
    }

    /// On every machine: the layer code with cuBLAS's semantics emulated on the CPU.
    #[test]
    fn the_gpu_layer_code_equals_the_cpu_path_on_emulated_blas() {
        compare(&EmulatedBlas);
    }

    /// Where a GPU is present (skipped, with a message, elsewhere: CI has none). The GPU is
    /// opened for this test alone, not selected for the process.
    #[cfg(feature = "cuda")]
    #[test]
    fn gpu_convolutions_equal_the_cpu_ones() {
        match crate::device::Gpu::open(0) {
            Ok(gpu) => compare(&gpu),
            Err(e) => eprintln!("skipped: no GPU to compare ({e})"),
        }
    }
}
