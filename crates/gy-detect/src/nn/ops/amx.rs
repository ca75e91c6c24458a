//! The convolutions' product on AMX tiles in bf16 with fp32 accumulation: an opt-in
//! precision (`Network::use_bf16`) for CPUs with AMX (Sapphire Rapids and later).
//!
//! One `tdpbf16ps` multiplies a 16 x 32 bf16 tile of weights by a 32 x 16 tile of pixels
//! into 16 x 16 fp32 sums: on this project's Xeon VM ~3 TFLOP/s on one core against ~0.1 for
//! the fp32 AVX-512 kernel. What costs is getting the operands into tiles: the weights are
//! packed once at load (16 output channels x 32 inputs per tile, zero-padded), the pixels per
//! strip of 32 columns (pairs of input rows interleaved, as the tiles' VNNI layout wants),
//! which is why the speed-up on whole layers is several times, not thirty.
//!
//! bf16 keeps 8 bits of mantissa: products carry ~0.4% relative error, accumulated in fp32.
//! The exact fp32 path stays the default (PyTorch equivalence is checked on it); this one is
//! checked against it (a relative error bound) and by detection scores (docs/BENCHMARKS.md).
//!
//! Rust's AMX intrinsics are not stable, so the five instructions are written as inline
//! assembly; Linux hands out the tile state only after `arch_prctl(ARCH_REQ_XCOMP_PERM)`.

use std::sync::OnceLock;

use super::gemm::Pixels;
use super::Act;

/// Output channels per weight tile.
const TM: usize = 16;
/// Inputs (K) per tile: 16 rows of 64 bytes hold 32 bf16.
const TK: usize = 32;
/// Pixels per C tile.
const TN: usize = 16;
/// Pixels per strip: two C tiles side by side.
const STRIP: usize = 2 * TN;

/// Whether AMX tiles with bf16 can be used: the CPU has AMX-TILE and AMX-BF16 and the kernel
/// granted this process the tile state.
pub fn available() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| {
        #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
        {
            let leaf7 = std::arch::x86_64::__cpuid_count(7, 0);
            let (amx_bf16, amx_tile) = (leaf7.edx & (1 << 22) != 0, leaf7.edx & (1 << 24) != 0);
            if !(amx_bf16 && amx_tile && std::arch::is_x86_feature_detected!("avx512f")) {
                return false;
            }
            const ARCH_REQ_XCOMP_PERM: libc::c_long = 0x1023;
            const XFEATURE_XTILEDATA: libc::c_long = 18;
            // SAFETY: a plain system call with integer arguments.
            unsafe { libc::syscall(libc::SYS_arch_prctl, ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA) == 0 }
        }
        #[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
        {
            false
        }
    })
}

/// f32 to bf16, rounding to nearest even (the values here are finite).
#[inline(always)]
pub fn bf16(x: f32) -> u16 {
    let b = x.to_bits();
    ((b + 0x7FFF + ((b >> 16) & 1)) >> 16) as u16
}

/// `m x k` weights as bf16 tiles: tile `(mb, kb)` holds rows `16 mb..` and inputs `32 kb..`,
/// 16 rows of 32 values, zero-padded at the edges.
#[derive(Debug, Clone)]
pub struct AmxWeights {
    m: usize,
    k: usize,
    k_tiles: usize,
    tiles: Vec<u16>,
}

impl AmxWeights {
    pub fn new(m: usize, k: usize, a: &[f32]) -> AmxWeights {
        assert_eq!(a.len(), m * k, "weights are m x k");
        let (m_tiles, k_tiles) = (m.div_ceil(TM), k.div_ceil(TK));
        let mut tiles = vec![0u16; m_tiles * k_tiles * TM * TK];
        for (row, weights) in a.chunks(k).enumerate() {
            for (kk, &v) in weights.iter().enumerate() {
                let tile = (row / TM) * k_tiles + kk / TK;
                tiles[(tile * TM + row % TM) * TK + kk % TK] = bf16(v);
            }
        }
        AmxWeights { m, k, k_tiles, tiles }
    }

    fn tile(&self, mb: usize, kb: usize) -> *const u16 {
        self.tiles[(mb * self.k_tiles + kb) * TM * TK..].as_ptr()
    }

    /// `c[m x n] = act(A . B + bias)`, as `PackedWeights::product`.
    ///
    /// # Safety
    /// As `PackedWeights::product`; and [`available`] must have returned true.
    pub unsafe fn product(&self, b: Pixels, n: usize, c: *mut f32, ldc: usize, bias: &[f32], act: Act) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the caller's promise.
        unsafe {
            tiles::product(self, b, n, c, ldc, bias, act)
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = (b, n, c, ldc, bias, act);
            unreachable!("AMX exists only on x86-64");
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod tiles {
    use std::arch::asm;

    use std::arch::x86_64::*;

    use super::{AmxWeights, Pixels, STRIP, TK, TM, TN};
    use crate::nn::ops::gemm::avx512::copy_run;
    use crate::nn::ops::{bias_act, Act};

    /// The tile configuration (palette 1): tmm0-3 the 2 x 2 sums, tmm4-5 weights, tmm6-7
    /// pixels; every tile 16 rows of 64 bytes.
    #[repr(C, align(64))]
    struct TileConfig {
        palette: u8,
        start_row: u8,
        reserved: [u8; 14],
        colsb: [u16; 16],
        rows: [u8; 16],
    }

    const CONFIG: TileConfig = {
        let mut colsb = [0u16; 16];
        let mut rows = [0u8; 16];
        let mut t = 0;
        while t < 8 {
            colsb[t] = 64;
            rows[t] = 16;
            t += 1;
        }
        TileConfig {
            palette: 1,
            start_row: 0,
            reserved: [0; 14],
            colsb,
            rows,
        }
    };

    #[repr(align(64))]
    struct Sums([f32; 2 * TM * STRIP]);

    /// # Safety
    /// As `AmxWeights::product`; the CPU has AMX and AVX-512 (checked by `available`).
    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) unsafe fn product(a: &AmxWeights, b: Pixels, n: usize, c: *mut f32, ldc: usize, bias: &[f32], act: Act) {
        assert_eq!(bias.len(), a.m, "one bias per row");
        let (m, k, k_tiles) = (a.m, a.k, a.k_tiles);
        let m_tiles = m.div_ceil(TM);
        // k x k convolutions gather a strip's pixels as f32 first (the gather is shared with
        // the fp32 kernel); 1x1 ones read the input rows directly.
        let mut gathered = match b {
            Pixels::Rows { .. } => Vec::new(),
            Pixels::Patches { .. } => vec![0.0f32; k_tiles * TK * STRIP],
        };
        // The strip as bf16 pairs: per K tile, two 16-row x 16-pair tiles (the strip's halves).
        let mut packed = vec![0u32; k_tiles * 2 * (TK / 2) * TN];
        let mut sums = Sums([0.0; 2 * TM * STRIP]);
        // SAFETY: the configuration is valid for palette 1 (8 tiles of 16 x 64 bytes).
        unsafe { asm!("ldtilecfg [{}]", in(reg) &CONFIG as *const TileConfig, options(nostack)) };
        for n0 in (0..n).step_by(STRIP) {
            let cols = STRIP.min(n - n0);
            match b {
                Pixels::Rows { ptr, ld } => {
                    // SAFETY: rows [0, k) of `ld`-strided B from column n0, `cols` columns.
                    unsafe { pack_rows(|r| ptr.add(r * ld + n0), k, cols, &mut packed, k_tiles) };
                }
                Pixels::Patches { .. } => {
                    // SAFETY: patches read only the tensor they borrow; copy_run needs AVX-512F.
                    unsafe { b.fill((0, k), (n0, cols), &mut gathered, STRIP, |d, s| copy_run(d, s)) };
                    gathered[k * STRIP..].fill(0.0);
                    let g = gathered.as_ptr();
                    // SAFETY: `gathered` holds k_tiles * 32 rows of STRIP values.
                    unsafe { pack_rows(|r| g.add(r * STRIP), k, STRIP, &mut packed, k_tiles) };
                }
            }
            let mut mb = 0;
            while mb < m_tiles {
                let pair = mb + 1 < m_tiles;
                // SAFETY: the tiles read are inside `a.tiles` and `packed` (full 1 KiB tiles,
                // 64-byte rows); `sums` has room for 2 x 2 tiles at a 128-byte row stride.
                unsafe {
                    asm!(
                        "tilezero tmm0",
                        "tilezero tmm1",
                        "tilezero tmm2",
                        "tilezero tmm3",
                        options(nostack)
                    );
                    for kb in 0..k_tiles {
                        let p0 = packed.as_ptr().add(kb * 2 * (TK / 2) * TN);
                        let p1 = p0.add((TK / 2) * TN);
                        asm!(
                            "tileloadd tmm6, [{p0} + {s}*1]",
                            "tileloadd tmm7, [{p1} + {s}*1]",
                            "tileloadd tmm4, [{w0} + {s}*1]",
                            "tdpbf16ps tmm0, tmm4, tmm6",
                            "tdpbf16ps tmm1, tmm4, tmm7",
                            p0 = in(reg) p0,
                            p1 = in(reg) p1,
                            w0 = in(reg) a.tile(mb, kb),
                            s = in(reg) 64usize,
                            options(nostack)
                        );
                        if pair {
                            asm!(
                                "tileloadd tmm5, [{w1} + {s}*1]",
                                "tdpbf16ps tmm2, tmm5, tmm6",
                                "tdpbf16ps tmm3, tmm5, tmm7",
                                w1 = in(reg) a.tile(mb + 1, kb),
                                s = in(reg) 64usize,
                                options(nostack)
                            );
                        }
                    }
                    let sp = sums.0.as_mut_ptr();
                    asm!(
                        "tilestored [{c0} + {s}*1], tmm0",
                        "tilestored [{c1} + {s}*1], tmm1",
                        "tilestored [{c2} + {s}*1], tmm2",
                        "tilestored [{c3} + {s}*1], tmm3",
                        c0 = in(reg) sp,
                        c1 = in(reg) sp.add(TN),
                        c2 = in(reg) sp.add(TM * STRIP),
                        c3 = in(reg) sp.add(TM * STRIP + TN),
                        s = in(reg) 4 * STRIP,
                        options(nostack)
                    );
                }
                let rows = (m - mb * TM).min(if pair { 2 * TM } else { TM });
                for r in 0..rows {
                    let o = mb * TM + r;
                    // SAFETY: row o, columns [n0, n0 + cols) of c: the caller's promise; the
                    // copy runs with AVX-512F (this function's features).
                    unsafe {
                        let dst = std::slice::from_raw_parts_mut(c.add(o * ldc + n0), cols);
                        copy_run(dst, &sums.0[r * STRIP..r * STRIP + cols]);
                        bias_act((dst, bias[o], act));
                    }
                }
                mb += 2;
            }
        }
        // SAFETY: releases this thread's tile state.
        unsafe { asm!("tilerelease", options(nostack)) };
    }

    /// Rows `0..k` of a strip (`row(r)` points at row r's first of `cols` values) into the
    /// tiles' layout: per K tile and strip half, 16 rows of 16 lanes, lane = the pixel's values
    /// of inputs 2r (low half) and 2r + 1 (high half) in bf16, rounded to nearest even; rows
    /// past k and columns past `cols` are zeros.
    ///
    /// # Safety
    /// `row(r)` must be valid for reads of `cols` values for every r < k; AVX-512F.
    #[target_feature(enable = "avx512f")]
    unsafe fn pack_rows(row: impl Fn(usize) -> *const f32, k: usize, cols: usize, packed: &mut [u32], k_tiles: usize) {
        let one = _mm512_set1_epi32(1);
        let half_ulp = _mm512_set1_epi32(0x7FFF);
        let high = _mm512_set1_epi32(0xFFFF_0000u32 as i32);
        let round = |v: __m512i| {
            _mm512_add_epi32(
                v,
                _mm512_add_epi32(half_ulp, _mm512_and_si512(_mm512_srli_epi32(v, 16), one)),
            )
        };
        for half in 0..2 {
            let lanes = cols.saturating_sub(half * TN).min(TN);
            let mask = ((1u32 << lanes) - 1) as __mmask16;
            let load = |r: usize| {
                if r < k && lanes > 0 {
                    // SAFETY: the caller's promise for rows below k; the mask stays in `cols`.
                    _mm512_castps_si512(unsafe { _mm512_maskz_loadu_ps(mask, row(r).add(half * TN)) })
                } else {
                    _mm512_setzero_si512()
                }
            };
            for kb in 0..k_tiles {
                let tile = &mut packed[(kb * 2 + half) * (TK / 2) * TN..][..(TK / 2) * TN];
                for r in 0..TK / 2 {
                    let (even, odd) = (load(kb * TK + 2 * r), load(kb * TK + 2 * r + 1));
                    let pair = _mm512_or_si512(_mm512_srli_epi32(round(even), 16), _mm512_and_si512(round(odd), high));
                    // SAFETY: row r of the tile: 16 lanes inside `packed`.
                    unsafe { _mm512_storeu_si512(tile[r * TN..].as_mut_ptr().cast(), pair) };
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::ops::conv::tests::{max_error, random_conv};
    use crate::nn::ops::gemm::PackedWeights;
    use crate::nn::Tensor;

    /// Uniform values in [-0.5, 0.5) from the convolution tests' seeded generator.
    fn values(n: usize, seed: u64) -> Vec<f32> {
        let (_, mut rnd) = random_conv((1, 1, 1, 1, 0, 1), seed);
        (0..n).map(|_| rnd()).collect()
    }

    #[test]
    fn bf16_rounds_to_nearest_even() {
        assert_eq!(bf16(1.0), 0x3F80);
        // 1 + 2^-8 is halfway between 1 and 1 + 2^-7: to even (1.0).
        assert_eq!(bf16(1.0 + 1.0 / 256.0), 0x3F80);
        assert_eq!(bf16(1.0 + 3.0 / 512.0), 0x3F81);
        assert_eq!(bf16(-2.0), 0xC000);
    }

    /// The tiles' product against the exact one, on ragged sizes (rows, inputs and pixels not
    /// multiples of the tiles) and with SiLU.
    #[test]
    fn the_tile_product_is_the_fp32_product_within_bf16_precision() {
        if !available() {
            eprintln!("skipped: this CPU (or kernel) has no AMX");
            return;
        }
        for &(m, k, n) in &[(16, 32, 32), (40, 70, 75), (3, 5, 7), (64, 288, 200)] {
            let a = values(m * k, 1);
            let b = values(k * n, 2);
            let bias = values(m, 3);
            let exact = PackedWeights::new(m, k, &a);
            let tiles = AmxWeights::new(m, k, &a);
            let (mut want, mut got) = (vec![0.0f32; m * n], vec![0.0f32; m * n]);
            for (out, amx) in [(&mut want, false), (&mut got, true)] {
                let pixels = Pixels::Rows { ptr: b.as_ptr(), ld: n };
                // SAFETY: b is k x n, out m x n.
                unsafe {
                    if amx {
                        tiles.product(pixels, n, out.as_mut_ptr(), n, &bias, Act::Silu);
                    } else {
                        exact.product(pixels, n, out.as_mut_ptr(), n, &bias, Act::Silu);
                    }
                }
            }
            // Each product term is off by <= 2^-8 relative; the sums of k terms of size 0.25
            // random signs stay well inside 0.01 sqrt(k).
            let bound = 0.01 * (k as f32).sqrt();
            let worst = want.iter().zip(&got).map(|(w, g)| (w - g).abs()).fold(0.0f32, f32::max);
            assert!(worst < bound, "{m}x{k}x{n}: worst {worst}, bound {bound}");
            assert!(worst > 0.0, "bf16 differs from fp32 somewhere");
        }
    }

    /// Whole convolutions, k x k ones included (their pixels gathered from the map, stride 2
    /// through the column phases, groups): bf16 within 2% of the largest output.
    #[test]
    fn convolutions_in_bf16_follow_fp32() {
        if !available() {
            eprintln!("skipped: this CPU (or kernel) has no AMX");
            return;
        }
        for shape in [
            (16, 32, 3, 2, 1, 1),
            (24, 40, 3, 1, 1, 1),
            (32, 64, 1, 1, 0, 1),
            (32, 48, 3, 1, 1, 2),
            (3, 16, 6, 2, 2, 1),
        ] {
            let (mut conv, mut rnd) = random_conv(shape, 7);
            let x = Tensor::from_vec(shape.0, 19, 23, (0..shape.0 * 19 * 23).map(|_| rnd()).collect());
            let want = conv.forward(&x);
            conv.use_bf16();
            let got = conv.forward(&x);
            let largest = want.data.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            let err = max_error(&want, &got);
            assert!(
                err < 0.02 * largest && err > 0.0,
                "{shape:?}: error {err}, largest {largest}"
            );
        }
    }
}
