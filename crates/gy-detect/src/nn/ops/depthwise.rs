//! Depthwise convolution (one `k x k` filter per channel) with bias and activation fused.
//!
//! GEMM does nothing for a filter that sees one channel, so this is a direct kernel. Each
//! channel is first copied into zero-padded rows, so every tap of every output is inside the
//! buffer: no border cases, and each tap is one multiply-add of a contiguous run of the padded
//! row into the outputs, 64 at a time in registers. For stride 2 the padded rows are split
//! into even and odd columns, which turns tap `kx` into a contiguous run of the `kx % 2` half
//! from `kx / 2`: the same kernel, no strided gathers. Channels are shared out to the pool.

use rayon::prelude::*;

use super::conv::Conv;
use super::{fast_path, silu, Act, Kernel};
use crate::nn::tensor::Tensor;

/// Outputs computed together: at most four AVX-512 registers, fewer on narrow maps (whose
/// rows would otherwise leave most lanes idle).
const BLOCK: usize = 64;
/// Below this many multiply-adds a layer runs on the calling thread. Measured on the 2-vCPU
/// VM with GY at 320x256 and 640x640, two threads (docs/BENCHMARKS.md): thresholds of 2^18
/// to 2^24 all beat 2^27 by 20-25% (fp32) and ~8% (bf16); 2^22 keeps the smallest layers,
/// whose work is shorter than waking the pool, on one thread. (A first measurement, when
/// the VM's two vCPUs slowed each other's AVX-512 work, had favoured 2^27.)
const PARALLEL_MACS: usize = 1 << 22;

pub(super) fn forward(conv: &Conv, x: &Tensor, ho: usize, wo: usize) -> Tensor {
    let mut out = Tensor::zeros(conv.c2, ho, wo);
    let kk = conv.k * conv.k;
    // One padded-channel buffer per thread, zeroed once: every channel writes the same
    // interior cells, so the padding stays zero (a buffer per channel cost more than the
    // filter on GY's 10 x 8 maps).
    let len = padded_len(conv, x.h, wo);
    let per_channel = |padded: &mut Vec<f32>, (c, dst): (usize, &mut [f32])| {
        let weights = &conv.weight[c * kk..(c + 1) * kk];
        let args = (
            conv,
            x.plane(c),
            (x.h, x.w),
            weights,
            conv.bias[c],
            (dst, &mut padded[..]),
            (ho, wo),
        );
        match wo.div_ceil(16) {
            1 => fast_path::<Channel<16>, _>(args),
            2 => fast_path::<Channel<32>, _>(args),
            3 => fast_path::<Channel<48>, _>(args),
            _ => fast_path::<Channel<BLOCK>, _>(args),
        }
    };
    if rayon::current_num_threads() > 1 && x.c * ho * wo * kk >= PARALLEL_MACS {
        out.data
            .par_chunks_mut(ho * wo)
            .enumerate()
            .for_each_init(|| vec![0.0f32; len], per_channel);
    } else {
        let mut padded = vec![0.0f32; len];
        out.data
            .chunks_mut(ho * wo)
            .enumerate()
            .for_each(|job| per_channel(&mut padded, job));
    }
    out
}

/// Values in a channel's padded buffer (see `channel`): `h + 2p` padded rows, each split into
/// `s` phases of `wo + k / s`, and `BLOCK` spare values at the end (a block always reads a
/// whole block's worth; the values past the row end feed only outputs that are not stored).
fn padded_len(conv: &Conv, h: usize, wo: usize) -> usize {
    (h + 2 * conv.p) * conv.s * (wo + conv.k / conv.s) + BLOCK
}

/// A channel's filter, its input plane and size, its output plane and size.
type ChannelArgs<'a> = (
    &'a Conv,
    &'a [f32],
    (usize, usize),
    &'a [f32],
    f32,
    (&'a mut [f32], &'a mut [f32]),
    (usize, usize),
);

/// One channel, `B` outputs at a time.
struct Channel<const B: usize>;

impl<'a, const B: usize> Kernel<ChannelArgs<'a>> for Channel<B> {
    type Output = ();
    #[inline(always)]
    fn run(args: ChannelArgs<'a>) {
        channel::<B>(args)
    }
}

#[inline(always)]
fn channel<const B: usize>((conv, src, (h, w), weights, bias, (dst, padded), (ho, wo)): ChannelArgs) {
    let (k, s, p) = (conv.k, conv.s, conv.p);
    assert!(s == 1 || s == 2, "depthwise stride {s} (yolov5's modules use 1 and 2)");
    // Padded rows, split by column parity for stride 2: `phase` p of padded row r holds padded
    // columns p, p + s, p + 2s, ... Each phase row is long enough for the last output's taps.
    let phase_len = wo + k / s;
    debug_assert_eq!(padded.len(), padded_len(conv, h, wo));
    for (y, srow) in src.chunks_exact(w).enumerate() {
        let row = (y + p) * s;
        if s == 1 {
            padded[row * phase_len + p..][..w].copy_from_slice(srow);
        } else {
            // Padded column xx + p goes to phase (xx + p) % s at (xx + p) / s.
            for phase in 0..s {
                let first = (phase + s - p % s) % s; // the first xx with (xx + p) % s == phase
                let dst = &mut padded[(row + phase) * phase_len + (first + p) / s..];
                for (d, &v) in dst.iter_mut().zip(srow.iter().skip(first).step_by(s)) {
                    *d = v;
                }
            }
        }
    }
    let block = Block {
        padded,
        phase_len,
        k,
        s,
        weights,
        bias,
        act: conv.act,
        wo,
    };
    // Output rows in groups of ROWS: each padded row is loaded once per group and feeds every
    // row of the group it is a tap of, and the group's accumulators are independent chains (one
    // row alone waits on the multiply-add latency at every tap).
    #[cfg(target_arch = "x86_64")]
    if super::avx512_allowed() {
        let mut oy = 0;
        while oy < ho {
            let r = ROWS.min(ho - oy);
            let rows = &mut dst[oy * wo..(oy + r) * wo];
            // SAFETY: the CPU has AVX-512F (checked just above).
            unsafe {
                match (B / 16, r) {
                    (1, ROWS) => avx512::rows::<1, ROWS>(&block, oy, rows),
                    (2, ROWS) => avx512::rows::<2, ROWS>(&block, oy, rows),
                    (3, ROWS) => avx512::rows::<3, ROWS>(&block, oy, rows),
                    (_, ROWS) => avx512::rows::<4, ROWS>(&block, oy, rows),
                    (1, _) => avx512::rows::<1, 1>(&block, oy, &mut rows[..wo]),
                    (2, _) => avx512::rows::<2, 1>(&block, oy, &mut rows[..wo]),
                    (3, _) => avx512::rows::<3, 1>(&block, oy, &mut rows[..wo]),
                    (_, _) => avx512::rows::<4, 1>(&block, oy, &mut rows[..wo]),
                }
            }
            oy += if r == ROWS { ROWS } else { 1 };
        }
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if super::avx2_allowed() {
        let mut oy = 0;
        while oy < ho {
            let r = ROWS.min(ho - oy);
            let rows = &mut dst[oy * wo..(oy + r) * wo];
            // SAFETY: the CPU has AVX2 and FMA (checked just above).
            unsafe {
                macro_rules! filter {
                    ($k:literal, $s:literal) => {
                        match (wo > 8, r) {
                            (false, ROWS) => avx2::rows::<1, ROWS, $k, $s>(&block, oy, rows),
                            (true, ROWS) => avx2::rows::<2, ROWS, $k, $s>(&block, oy, rows),
                            (false, _) => avx2::rows::<1, 1, $k, $s>(&block, oy, &mut rows[..wo]),
                            (true, _) => avx2::rows::<2, 1, $k, $s>(&block, oy, &mut rows[..wo]),
                        }
                    };
                }
                match (block.k, block.s) {
                    (5, 1) => filter!(5, 1),
                    (3, 1) => filter!(3, 1),
                    (5, 2) => filter!(5, 2),
                    (3, 2) => filter!(3, 2),
                    _ => filter!(0, 0),
                }
            }
            oy += if r == ROWS { ROWS } else { 1 };
        }
        return;
    }
    let mut oy = 0;
    while oy + ROWS <= ho {
        block.rows::<B, ROWS>(oy, &mut dst[oy * wo..(oy + ROWS) * wo]);
        oy += ROWS;
    }
    while oy < ho {
        block.rows::<B, 1>(oy, &mut dst[oy * wo..(oy + 1) * wo]);
        oy += 1;
    }
}

/// Output rows computed together.
const ROWS: usize = 4;

/// A padded channel and its filter, ready to produce output rows.
struct Block<'a> {
    padded: &'a [f32],
    phase_len: usize,
    k: usize,
    s: usize,
    weights: &'a [f32],
    bias: f32,
    act: Act,
    wo: usize,
}

impl Block<'_> {
    /// Output rows `[oy, oy + R)` into `dst` (`R` rows of `wo`), `B` columns at a time.
    #[inline(always)]
    fn rows<const B: usize, const R: usize>(&self, oy: usize, dst: &mut [f32]) {
        let (k, s, wo) = (self.k, self.s, self.wo);
        let mut ox = 0;
        while ox < wo {
            let n = B.min(wo - ox);
            let mut acc = [[self.bias; B]; R];
            for row in oy * s..(oy + R - 1) * s + k {
                for kx in 0..k {
                    let start = (row * s + kx % s) * self.phase_len + kx / s + ox;
                    let v: &[f32; B] = self.padded[start..start + B].try_into().expect("a full block");
                    for (r, acc) in acc.iter_mut().enumerate() {
                        // This padded row is tap row `ky` of output row oy + r, if any.
                        let Some(ky) = row.checked_sub((oy + r) * s).filter(|&ky| ky < k) else {
                            continue;
                        };
                        let wt = self.weights[ky * k + kx];
                        for l in 0..B {
                            acc[l] += wt * v[l];
                        }
                    }
                }
            }
            for (r, acc) in acc.iter_mut().enumerate() {
                if self.act == Act::Silu {
                    acc[..n].iter_mut().for_each(|v| *v = silu(*v));
                }
                dst[r * wo + ox..r * wo + ox + n].copy_from_slice(&acc[..n]);
            }
            ox += n;
        }
    }
}

/// The same kernel with explicit AVX-512 registers: written as plain Rust, LLVM kept the
/// accumulators on the stack and did not fuse the multiply-adds.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    use super::super::gemm::avx512::silu16;
    use super::super::Act;
    use super::Block;

    /// Output rows `[oy, oy + R)` into `dst`, `16 V` columns at a time.
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) unsafe fn rows<const V: usize, const R: usize>(block: &Block, oy: usize, dst: &mut [f32]) {
        let (k, s, wo) = (block.k, block.s, block.wo);
        assert!(dst.len() >= R * wo);
        let mut ox = 0;
        while ox < wo {
            let n = (16 * V).min(wo - ox);
            let masks: [__mmask16; V] = std::array::from_fn(|v| {
                let lanes = n.saturating_sub(16 * v).min(16);
                ((1u32 << lanes) - 1) as __mmask16
            });
            let mut acc = [[_mm512_set1_ps(block.bias); V]; R];
            for row in oy * s..(oy + R - 1) * s + k {
                for kx in 0..k {
                    let start = (row * s + kx % s) * block.phase_len + kx / s + ox;
                    assert!(start + n <= block.padded.len());
                    // SAFETY: the masks cover n values from `start`, inside `padded` (asserted).
                    let v: [__m512; V] = std::array::from_fn(|v| unsafe {
                        _mm512_maskz_loadu_ps(masks[v], block.padded.as_ptr().add(start + 16 * v))
                    });
                    for (r, acc) in acc.iter_mut().enumerate() {
                        // This padded row is tap row `ky` of output row oy + r, if any.
                        let Some(ky) = row.checked_sub((oy + r) * s).filter(|&ky| ky < k) else {
                            continue;
                        };
                        let wt = _mm512_set1_ps(block.weights[ky * k + kx]);
                        for (a, &x) in acc.iter_mut().zip(&v) {
                            *a = _mm512_fmadd_ps(wt, x, *a);
                        }
                    }
                }
            }
            for (r, acc) in acc.iter().enumerate() {
                let out = &mut dst[r * wo + ox..r * wo + ox + n];
                for (v, &a) in acc.iter().enumerate() {
                    let a = if block.act == Act::Silu { silu16(a) } else { a };
                    // SAFETY: the mask covers the part of `out`'s n values in vector v.
                    unsafe { _mm512_mask_storeu_ps(out.as_mut_ptr().add(16 * v), masks[v], a) };
                }
            }
            ox += n;
        }
    }
}

/// The kernel in AVX2 registers: 16 columns (two vectors) of four output rows in 8 of the 16
/// registers. The portable version's 32- and 64-column blocks do not fit in 16 registers, and
/// compiled for AVX2 it spilled its accumulators (8-10% of a GY pass on a Zen 3 core).
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::super::gemm::avx2::silu8;
    use super::super::Act;
    use super::Block;

    /// Output rows `[oy, oy + R)` into `dst`, `8 V` columns at a time. `K` and `S`: the
    /// filter's size and stride where known when compiling (GY's 5x5 and 3x3, strides 1 and
    /// 2), so that the tap loops unroll and which output row a padded row feeds is decided at
    /// compile time; 0 reads them from the block.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn rows<const V: usize, const R: usize, const K: usize, const S: usize>(
        block: &Block,
        oy: usize,
        dst: &mut [f32],
    ) {
        let k = if K > 0 { K } else { block.k };
        let s = if S > 0 { S } else { block.s };
        debug_assert_eq!((k, s), (block.k, block.s));
        let (wo, phase_len) = (block.wo, block.phase_len);
        let weights = &block.weights[..k * k];
        assert!(dst.len() >= R * wo);
        let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let mut ox = 0;
        while ox < wo {
            let n = (8 * V).min(wo - ox);
            let masks: [__m256i; V] =
                std::array::from_fn(|v| _mm256_cmpgt_epi32(_mm256_set1_epi32(n.saturating_sub(8 * v) as i32), lanes));
            // Whole vectors: past a row's end they read the next row or the buffer's spare
            // block, which feed only lanes that are not stored. The last tap (bottom padded
            // row, last phase, last column) reads furthest.
            let furthest = (((oy + R - 1) * s + k - 1) * s + s - 1) * phase_len + (k - 1) / s + ox;
            assert!(furthest + 8 * V <= block.padded.len());
            let mut acc = [[_mm256_set1_ps(block.bias); V]; R];
            // Padded row oy s + t is tap row t - r s of output row oy + r, where that is in [0, k).
            for t in 0..(R - 1) * s + k {
                let row = oy * s + t;
                for kx in 0..k {
                    let start = (row * s + kx % s) * phase_len + kx / s + ox;
                    // SAFETY: 8 V values from `start` <= `furthest`, inside `padded` (asserted).
                    let v: [__m256; V] =
                        std::array::from_fn(|v| unsafe { _mm256_loadu_ps(block.padded.as_ptr().add(start + 8 * v)) });
                    for (r, acc) in acc.iter_mut().enumerate() {
                        let Some(ky) = t.checked_sub(r * s).filter(|&ky| ky < k) else {
                            continue;
                        };
                        let wt = _mm256_broadcast_ss(&weights[ky * k + kx]);
                        for (a, &x) in acc.iter_mut().zip(&v) {
                            *a = _mm256_fmadd_ps(wt, x, *a);
                        }
                    }
                }
            }
            for (r, acc) in acc.iter().enumerate() {
                let out = &mut dst[r * wo + ox..r * wo + ox + n];
                for (v, &a) in acc.iter().enumerate() {
                    let a = if block.act == Act::Silu { silu8(a) } else { a };
                    // SAFETY: the whole vector or the mask lies inside `out`'s n values;
                    // masked stores only at the edge (they are slow on AMD's cores).
                    unsafe {
                        if n == 8 * V {
                            _mm256_storeu_ps(out.as_mut_ptr().add(8 * v), a);
                        } else {
                            _mm256_maskstore_ps(out.as_mut_ptr().add(8 * v), masks[v], a);
                        }
                    }
                }
            }
            ox += n;
        }
    }
}
