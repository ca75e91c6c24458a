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
/// Bytes of packed strips held at once (a panel): about half this Xeon's 2 MiB L2, so the
/// panel stays there while each pair of weight tiles' rows runs over it.
const PANEL_BYTES: usize = 1 << 20;

/// Whether AMX tiles with bf16 can be used: the CPU has AMX-TILE and AMX-BF16 and the kernel
/// granted this process the tile state.
pub fn available() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| {
        #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
        {
            let leaf7 = std::arch::x86_64::__cpuid_count(7, 0);
            let (amx_bf16, amx_tile) = (leaf7.edx & (1 << 22) != 0, leaf7.edx & (1 << 24) != 0);
            // Every AMX CPU has these too (the pixels are converted with AVX512-BF16), but a
            // hypervisor may hide some: check rather than assume.
            let vectors = std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx512bw")
                && std::arch::is_x86_feature_detected!("avx512bf16");
            if !(amx_bf16 && amx_tile && vectors) {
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

    use super::{AmxWeights, Pixels, PANEL_BYTES, STRIP, TK, TM, TN};
    use crate::nn::ops::gemm::avx512::silu16;
    use crate::nn::ops::gemm::Tap;
    use crate::nn::ops::Act;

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
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16,avx2,fma")]
    pub(super) unsafe fn product(a: &AmxWeights, b: Pixels, n: usize, c: *mut f32, ldc: usize, bias: &[f32], act: Act) {
        assert_eq!(bias.len(), a.m, "one bias per row");
        let (m, k, k_tiles) = (a.m, a.k, a.k_tiles);
        let m_tiles = m.div_ceil(TM);
        // A k x k convolution's im2col rows: where each reads, worked out once.
        if let Pixels::Patches { s, split, .. } = b {
            assert!(split || s <= 2, "the bf16 gather reads strides above 2 from split rows");
        }
        let taps = b.taps(k);
        // The strip as bf16 pairs: per K tile, two 16-row x 16-pair tiles (the strip's halves).
        // Strips are packed a panel at a time and every pair of weight tiles' rows is run over
        // the whole panel: deep layers have megabytes of weights and few pixels (GY's P5 has
        // 80), so reloading all weights for every strip of 32 was what bounded them.
        let strip_len = k_tiles * 2 * (TK / 2) * TN;
        let panel = (PANEL_BYTES / (4 * strip_len)).clamp(1, n.div_ceil(STRIP));
        let mut packed = vec![0u32; panel * strip_len];
        let mut sums = Sums([0.0; 2 * TM * STRIP]);
        // SAFETY: the configuration is valid for palette 1 (8 tiles of 16 x 64 bytes).
        unsafe { asm!("ldtilecfg [{}]", in(reg) &CONFIG as *const TileConfig, options(nostack)) };
        for p0 in (0..n).step_by(panel * STRIP) {
            let strips = (n - p0).div_ceil(STRIP).min(panel);
            for (j, strip) in packed.chunks_exact_mut(strip_len).take(strips).enumerate() {
                let n0 = p0 + j * STRIP;
                let cols = STRIP.min(n - n0);
                match b {
                    Pixels::Rows { ptr, ld } => {
                        let masks =
                            [0, 1].map(|half| ((1u32 << cols.saturating_sub(half * TN).min(TN)) - 1) as __mmask16);
                        let rows = DirectRows {
                            ptr: ptr.wrapping_add(n0),
                            ld,
                            masks,
                        };
                        // SAFETY: rows [0, k) of `ld`-strided B from column n0 hold `cols`
                        // values (the caller's promise); AVX-512F, BW and BF16 (this
                        // function's features).
                        unsafe { pack_rows(&rows, k, strip, k_tiles) };
                    }
                    Pixels::Patches { x, first, s, wo, .. } => {
                        let rows = PatchRows {
                            x,
                            taps: &taps,
                            strip: Strip::new(first + n0, cols, wo, s),
                        };
                        // SAFETY: the taps describe `x`; AVX-512F, BW and BF16 (this
                        // function's features).
                        unsafe { pack_rows(&rows, k, strip, k_tiles) };
                    }
                }
            }
            let mut mb = 0;
            while mb < m_tiles {
                let pair = mb + 1 < m_tiles;
                for (j, strip) in packed.chunks_exact(strip_len).take(strips).enumerate() {
                    let n0 = p0 + j * STRIP;
                    let cols = STRIP.min(n - n0);
                    // SAFETY: the tiles read are inside `a.tiles` and `strip` (full 1 KiB
                    // tiles, 64-byte rows); `sums` has room for 2 x 2 tiles at a 128-byte row
                    // stride.
                    unsafe {
                        asm!(
                            "tilezero tmm0",
                            "tilezero tmm1",
                            "tilezero tmm2",
                            "tilezero tmm3",
                            options(nostack)
                        );
                        for kb in 0..k_tiles {
                            let p0 = strip.as_ptr().add(kb * 2 * (TK / 2) * TN);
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
                        // SAFETY: row o, columns [n0, n0 + cols) of c: the caller's promise.
                        unsafe { store_row(c.add(o * ldc + n0), &sums.0[r * STRIP..][..STRIP], cols, bias[o], act) };
                    }
                }
                mb += 2;
            }
        }
        // SAFETY: releases this thread's tile state.
        unsafe { asm!("tilerelease", options(nostack)) };
    }

    /// Rows `0..k` of a strip into the tiles' layout: per K tile and strip half, 16 rows of 16
    /// lanes, lane = the pixel's values of inputs 2r (low half) and 2r + 1 (high half) in
    /// bf16, rounded to nearest even; `src.row(r)` gives row r's 32 values as the two halves
    /// (zeros past the strip's columns), rows past k are zeros. One `vcvtne2ps2bf16` rounds two
    /// rows and one `vpermw` interleaves them (the integer rounding this replaced took 5x the
    /// instructions, and packing is most of a narrow layer's cost).
    ///
    /// # Safety
    /// `src.row(r)` must be safe to call for r < k; AVX-512F, BW, BF16.
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16,avx2,fma")]
    unsafe fn pack_rows(src: &impl StripRows, k: usize, packed: &mut [u32], k_tiles: usize) {
        // Word 2i of the result is word i of the even row's half, word 2i + 1 word i of the
        // odd row's (which cvtne2ps puts at 16 + i).
        let interleave = _mm512_set_epi16(
            31, 15, 30, 14, 29, 13, 28, 12, 27, 11, 26, 10, 25, 9, 24, 8, 23, 7, 22, 6, 21, 5, 20, 4, 19, 3, 18, 2, 17,
            1, 16, 0,
        );
        let zero = _mm512_setzero_ps();
        let pair = |even: __m512, odd: __m512| {
            // SAFETY: a bf16 vector is 32 words, as an integer vector.
            let words: __m512i = unsafe { std::mem::transmute(_mm512_cvtne2ps_pbh(odd, even)) };
            _mm512_permutexvar_epi16(interleave, words)
        };
        for kb in 0..k_tiles {
            let (lo, hi) = packed[kb * 2 * (TK / 2) * TN..][..2 * (TK / 2) * TN].split_at_mut((TK / 2) * TN);
            for r in 0..TK / 2 {
                let row = kb * TK + 2 * r;
                let (even, odd) = (
                    // SAFETY: rows below k (pack_rows' promise).
                    if row < k { unsafe { src.row(row) } } else { (zero, zero) },
                    if row + 1 < k {
                        unsafe { src.row(row + 1) }
                    } else {
                        (zero, zero)
                    },
                );
                // SAFETY: row r of the two half tiles: 16 lanes each, inside `packed`.
                unsafe {
                    _mm512_storeu_si512(lo[r * TN..].as_mut_ptr().cast(), pair(even.0, odd.0));
                    _mm512_storeu_si512(hi[r * TN..].as_mut_ptr().cast(), pair(even.1, odd.1));
                }
            }
        }
    }

    /// The rows of a strip's B (32 columns as two 16-lane halves, zeros past its columns).
    /// Trait methods marked `inline(always)` rather than closures, so that they are compiled
    /// into `pack_rows` with its features (a closure stayed a call per row: a third of a
    /// layer's time).
    trait StripRows {
        /// # Safety
        /// `r` below the product's k; called from code with AVX-512F.
        unsafe fn row(&self, r: usize) -> (__m512, __m512);
    }

    /// A 1x1 convolution's B: the input rows themselves, from the strip's first column.
    struct DirectRows {
        ptr: *const f32,
        ld: usize,
        masks: [__mmask16; 2],
    }

    impl StripRows for DirectRows {
        #[inline(always)]
        unsafe fn row(&self, r: usize) -> (__m512, __m512) {
            let at = self.ptr.wrapping_add(r * self.ld);
            // SAFETY: row r holds the strip's columns (the product's promise); the masks stay
            // inside them.
            unsafe {
                (
                    _mm512_maskz_loadu_ps(self.masks[0], at),
                    _mm512_maskz_loadu_ps(self.masks[1], at.wrapping_add(TN)),
                )
            }
        }
    }

    /// A k x k convolution's B, gathered from the map.
    struct PatchRows<'a> {
        x: &'a crate::nn::Tensor,
        taps: &'a [Tap],
        strip: Strip,
    }

    impl StripRows for PatchRows<'_> {
        #[inline(always)]
        unsafe fn row(&self, r: usize) -> (__m512, __m512) {
            // SAFETY: the taps describe `x` (`product` built them on it).
            unsafe { gather(self.x, &self.taps[r], &self.strip) }
        }
    }

    /// A run of a strip half's lanes `[l0, l1)` that lies in one output row: lane l is output
    /// pixel `(oy, ox0 + l - l0)`; `oys` = oy * stride.
    #[derive(Clone, Copy, Default)]
    struct Segment {
        l0: usize,
        l1: usize,
        oys: isize,
        ox0: usize,
    }

    /// A strip half (16 lanes) cut at output rows: up to 16 runs (one-pixel-wide maps).
    struct Segments {
        runs: [Segment; TN],
        len: usize,
    }

    impl Segments {
        /// Half `half` of the strip of `cols` pixels from pixel `start` of a `wo`-wide map.
        fn new(start: usize, cols: usize, half: usize, wo: usize, s: usize) -> Segments {
            let mut runs = [Segment::default(); TN];
            let (mut len, mut l) = (0, 0);
            let lanes = cols.saturating_sub(half * TN).min(TN);
            while l < lanes {
                let pixel = start + half * TN + l;
                let (oy, ox) = (pixel / wo, pixel % wo);
                let run = (wo - ox).min(lanes - l);
                runs[len] = Segment {
                    l0: l,
                    l1: l + run,
                    oys: (oy * s) as isize,
                    ox0: ox,
                };
                len += 1;
                l += run;
            }
            Segments { runs, len }
        }

        fn runs(&self) -> &[Segment] {
            &self.runs[..self.len]
        }
    }

    /// Where a strip's pixels lie in the output map: when all 32 are in one output row (most
    /// strips of wide maps), that row (`oys` = oy * stride) and its first column; else its two
    /// halves cut at rows.
    // One per strip, on the stack: boxing the cut case would allocate per strip.
    #[allow(clippy::large_enum_variant)]
    enum Strip {
        Row { oys: isize, ox0: usize },
        Cut([Segments; 2]),
    }

    impl Strip {
        fn new(start: usize, cols: usize, wo: usize, s: usize) -> Strip {
            let (oy, ox0) = (start / wo, start % wo);
            if cols == STRIP && ox0 + STRIP <= wo {
                Strip::Row {
                    oys: (oy * s) as isize,
                    ox0,
                }
            } else {
                Strip::Cut([0, 1].map(|half| Segments::new(start, cols, half, wo, s)))
            }
        }
    }

    /// One im2col row's 32 values of a strip (as two halves), straight from the map (plain,
    /// or column-phase-split for strides above 2): two plain loads when the strip is inside one row and the
    /// tap's columns, else one masked load per output row a half touches, padding lanes zero.
    ///
    /// # Safety
    /// `tap` must describe `x` (`Tap::new` on it); called from code with AVX-512F.
    #[inline(always)]
    unsafe fn gather(x: &crate::nn::Tensor, tap: &Tap, strip: &Strip) -> (__m512, __m512) {
        match strip {
            &Strip::Row { oys, ox0 } => {
                let iy = oys + tap.dy;
                if iy >= 0 && iy < x.h as isize && tap.lo <= ox0 && ox0 + STRIP <= tap.hi {
                    // Output columns ox0..ox0 + 32 all read inside row iy (Tap's promise).
                    let at = tap.plane + iy as usize * x.w + (ox0 as isize * tap.step as isize + tap.col) as usize;
                    if tap.step == 1 {
                        let run = &x.data[at..at + STRIP];
                        // SAFETY: `run` holds 32 values.
                        return unsafe { (_mm512_loadu_ps(run.as_ptr()), _mm512_loadu_ps(run.as_ptr().add(TN))) };
                    }
                    // Stride 2: every other of 63 values (the 64th may lie past the tensor).
                    let run = &x.data[at..at + 2 * STRIP - 1];
                    let p = run.as_ptr();
                    // SAFETY: the loads stay in `run` (the last one masked to its 15 values).
                    unsafe {
                        let even = |a: __m512, b: __m512| _mm512_permutex2var_ps(a, evens(), b);
                        (
                            even(_mm512_loadu_ps(p), _mm512_loadu_ps(p.add(TN))),
                            even(
                                _mm512_loadu_ps(p.add(2 * TN)),
                                _mm512_maskz_loadu_ps(0x7FFF, p.add(3 * TN)),
                            ),
                        )
                    }
                } else {
                    let first = Segment {
                        l0: 0,
                        l1: TN,
                        oys,
                        ox0,
                    };
                    let second = Segment { ox0: ox0 + TN, ..first };
                    // SAFETY: the caller's promise.
                    unsafe { (gather_half(x, tap, &[first]), gather_half(x, tap, &[second])) }
                }
            }
            // SAFETY: the caller's promise.
            Strip::Cut([a, b]) => unsafe { (gather_half(x, tap, a.runs()), gather_half(x, tap, b.runs())) },
        }
    }

    /// One im2col row's 16 values of a strip half: one masked load per output row the half
    /// touches, padding lanes zero.
    ///
    /// # Safety
    /// `tap` must describe `x` (`Tap::new` on it); called from code with AVX-512F.
    #[inline(always)]
    unsafe fn gather_half(x: &crate::nn::Tensor, tap: &Tap, runs: &[Segment]) -> __m512 {
        // SAFETY: plain register arithmetic (AVX-512F, the caller's).
        let (mut v, mut lo, mut hi) = unsafe { (_mm512_setzero_ps(), _mm512_setzero_ps(), _mm512_setzero_ps()) };
        let strided = tap.step != 1;
        for seg in runs {
            let iy = seg.oys + tap.dy;
            if iy < 0 || iy >= x.h as isize {
                continue;
            }
            let (a, b) = (seg.ox0.max(tap.lo), (seg.ox0 + seg.l1 - seg.l0).min(tap.hi));
            if a >= b {
                continue;
            }
            let (la, lb) = (seg.l0 + a - seg.ox0, seg.l0 + b - seg.ox0);
            let lanes = ((1u32 << lb) - 1) & !((1u32 << la) - 1);
            // Lane l reads x.data[plane + iy * w + col + (ox0 + l - l0) * step]: for the lanes
            // in the mask that is output column ox in [a, b), inside the row (Tap's promise);
            // the other lanes are not read, so the base may lie outside the tensor.
            let row = x.data.as_ptr().wrapping_add(tap.plane + iy as usize * x.w);
            let base = row.wrapping_offset(tap.col + (seg.ox0 as isize - seg.l0 as isize) * tap.step as isize);
            if tap.step == 1 {
                // SAFETY: as above, only the masked lanes are read and they are in `x.data`.
                v = unsafe { _mm512_mask_loadu_ps(v, lanes as __mmask16, base) };
            } else {
                // Stride 2: lane l's value is element 2l of a 32-value window; load the
                // window's needed elements (mask bits spread to the even positions) into
                // `lo` (elements 0..16) and `hi` (16..32), merging segment by segment.
                let wide = spread_to_even(lanes);
                // SAFETY: as above, element 2l is read only for the lanes in the mask.
                unsafe {
                    lo = _mm512_mask_loadu_ps(lo, wide as __mmask16, base);
                    hi = _mm512_mask_loadu_ps(hi, (wide >> 16) as __mmask16, base.wrapping_add(TN));
                }
            }
        }
        if strided {
            // SAFETY: plain register arithmetic (AVX-512F, the caller's).
            v = unsafe { _mm512_permutex2var_ps(lo, evens(), hi) };
        }
        v
    }

    /// Bit l of `lanes` (l < 16) moved to bit 2l.
    #[inline(always)]
    fn spread_to_even(lanes: u32) -> u32 {
        let mut x = lanes & 0xFFFF;
        x = (x | (x << 8)) & 0x00FF_00FF;
        x = (x | (x << 4)) & 0x0F0F_0F0F;
        x = (x | (x << 2)) & 0x3333_3333;
        (x | (x << 1)) & 0x5555_5555
    }

    /// The indices 0, 2, ..., 30: `permutex2var` with them takes the even elements of two
    /// vectors.
    #[inline(always)]
    unsafe fn evens() -> __m512i {
        // SAFETY: plain register arithmetic (AVX-512F, the caller's).
        unsafe { _mm512_set_epi32(30, 28, 26, 24, 22, 20, 18, 16, 14, 12, 10, 8, 6, 4, 2, 0) }
    }

    /// `dst[..cols] = act(sums[..cols] + bias)`: the sums of one output channel out of the
    /// tiles' buffer, bias and SiLU on the way (one pass; SiLU's division by a reciprocal
    /// estimate and a Newton step, which is what keeps the epilogue from costing more than the
    /// product in narrow layers; within 2 ulp of the division).
    ///
    /// # Safety
    /// `dst` valid for writes of `cols <= STRIP` values; AVX-512F.
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16,avx2,fma")]
    unsafe fn store_row(dst: *mut f32, sums: &[f32], cols: usize, bias: f32, act: Act) {
        let b = _mm512_set1_ps(bias);
        for (half, chunk) in sums.chunks_exact(TN).enumerate() {
            let lanes = cols.saturating_sub(half * TN).min(TN);
            if lanes == 0 {
                break;
            }
            let mask = ((1u32 << lanes) - 1) as __mmask16;
            // SAFETY: `chunk` holds 16 values.
            let x = _mm512_add_ps(unsafe { _mm512_loadu_ps(chunk.as_ptr()) }, b);
            let y = match act {
                Act::Silu => silu16(x),
                Act::None => x,
            };
            // SAFETY: the mask covers the `lanes` values of `dst` past `half * TN`.
            unsafe { _mm512_mask_storeu_ps(dst.add(half * TN), mask, y) };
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

    /// Bands shared between threads (each thread configures its own tiles) give the bands'
    /// results on one thread, bit for bit.
    #[test]
    fn threads_do_not_change_bf16_results() {
        if !available() {
            eprintln!("skipped: this CPU (or kernel) has no AMX");
            return;
        }
        for (i, shape) in [(32, 64, 3, 1, 1, 1), (32, 64, 3, 2, 1, 1), (64, 128, 1, 1, 0, 1)]
            .into_iter()
            .enumerate()
        {
            let (mut conv, mut rnd) = random_conv(shape, 50 + i as u64);
            conv.use_bf16();
            let x = Tensor::from_vec(shape.0, 160, 128, (0..shape.0 * 160 * 128).map(|_| rnd()).collect());
            let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
            let three = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap();
            assert_eq!(
                one.install(|| conv.forward(&x)),
                three.install(|| conv.forward(&x)),
                "{shape:?}"
            );
        }
    }

    /// Whole convolutions, k x k ones included (their pixels gathered from the map, stride 2
    /// from the plain map, groups): bf16 within 2% of the largest output.
    #[test]
    fn convolutions_in_bf16_follow_fp32() {
        if !available() {
            eprintln!("skipped: this CPU (or kernel) has no AMX");
            return;
        }
        // Maps from one pixel (every strip cut at many rows, most taps in the padding) to ones
        // wide enough for whole-row strips, and one tall enough to be split into bands.
        for (h, w) in [(19, 23), (1, 1), (2, 3), (7, 40), (9, 70), (150, 96)] {
            for shape in [
                (16, 32, 3, 2, 1, 1),
                (24, 40, 3, 1, 1, 1),
                (32, 64, 1, 1, 0, 1),
                (32, 48, 3, 1, 1, 2),
                (3, 16, 6, 2, 2, 1),
            ] {
                let (mut conv, mut rnd) = random_conv(shape, 7);
                if h + 2 * conv.p < conv.k || w + 2 * conv.p < conv.k {
                    continue;
                }
                let x = Tensor::from_vec(shape.0, h, w, (0..shape.0 * h * w).map(|_| rnd()).collect());
                let want = conv.forward(&x);
                conv.use_bf16();
                let got = conv.forward(&x);
                let largest = want.data.iter().fold(0.0f32, |m, v| m.max(v.abs()));
                let err = max_error(&want, &got);
                assert!(
                    err < 0.02 * largest && err > 0.0,
                    "{shape:?} on {h}x{w}: error {err}, largest {largest}"
                );
            }
        }
    }
}
