//! Procedural textures, generated once per scene from the seed into small tiling images and
//! sampled bilinearly: real feature trackers need texture (corners at several scales), and a
//! lookup is far cheaper per pixel than evaluating noise.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// How a pixel samples a surface's texture.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TextureFilter {
    /// One bilinear lookup at the pixel's centre (the suites' renderer until 2026-12-24).
    #[default]
    Bilinear,
    /// Trilinear mip-mapping by the pixel's footprint: far and grazing surfaces do not alias.
    Mipmap,
}

/// A tiling RGB texture covering `metres` x `metres` of surface, with its mip-map: the same
/// image box-filtered to half the resolution, again and again down to one texel.
#[derive(Debug, Clone)]
pub struct Texture {
    pub size: usize,
    pub metres: f32,
    pub rgb: Vec<[f32; 3]>,
    /// Level k (k = 1, 2, ...) at `mips[k - 1]`, `size >> k` texels a side.
    mips: Vec<Vec<[f32; 3]>>,
}

impl Texture {
    /// A texture of `size` x `size` texels (a power of two), with its mip-map.
    pub fn new(size: usize, metres: f32, rgb: Vec<[f32; 3]>) -> Texture {
        assert!(
            size.is_power_of_two() && rgb.len() == size * size,
            "texture is size x size texels"
        );
        let mut mips: Vec<Vec<[f32; 3]>> = Vec::new();
        let mut n = size;
        while n > 1 {
            let finer = mips.last().unwrap_or(&rgb);
            let half = n / 2;
            let coarser = (0..half * half)
                .map(|i| {
                    let (x, y) = (2 * (i % half), 2 * (i / half));
                    let p = |xx: usize, yy: usize| finer[yy * n + xx];
                    let (a, b, c, d) = (p(x, y), p(x + 1, y), p(x, y + 1), p(x + 1, y + 1));
                    std::array::from_fn(|k| 0.25 * (a[k] + b[k] + c[k] + d[k]))
                })
                .collect();
            mips.push(coarser);
            n = half;
        }
        Texture {
            size,
            metres,
            rgb,
            mips,
        }
    }

    /// Bilinear, wrapping lookup at surface coordinates `(u, v)` in metres; colours in 0..255.
    #[inline]
    pub fn sample(&self, u: f32, v: f32) -> [f32; 3] {
        bilinear(
            &self.rgb,
            self.size,
            u / self.metres * self.size as f32,
            v / self.metres * self.size as f32,
        )
    }

    /// Trilinear mip-mapped lookup for a pixel whose footprint on the surface is `footprint`
    /// metres across: the level whose texels are that size, so that a pixel sees the average
    /// of the texture under it, as a real lens and pixel integrate it. Plain [`Self::sample`]
    /// where a pixel covers less than a texel. Without this, a far surface's fine texture
    /// aliases: what the camera sees there changes with sub-pixel motion of the camera, which
    /// no real surface does.
    #[inline]
    pub fn sample_footprint(&self, u: f32, v: f32, footprint: f32) -> [f32; 3] {
        let texels = footprint * self.size as f32 / self.metres;
        if texels <= 1.0 {
            return self.sample(u, v);
        }
        let level = texels.log2().min(self.mips.len() as f32);
        let fine = level.floor() as usize;
        let t = level - fine as f32;
        // Texel coordinates at level 0; texel j of level k covers level-0 texels 2^k j ..
        // 2^k (j + 1) - 1, whose centre lies (2^k - 1) / 2 level-0 texels to the right of
        // theirs: without that offset the image would shift as a surface moves from one level
        // to the next.
        let (x0, y0) = (u / self.metres * self.size as f32, v / self.metres * self.size as f32);
        let at = |k: usize| -> [f32; 3] {
            let grid = if k == 0 { &self.rgb } else { &self.mips[k - 1] };
            let scale = (1usize << k) as f32;
            let offset = 0.5 * (scale - 1.0);
            bilinear(grid, self.size >> k, (x0 - offset) / scale, (y0 - offset) / scale)
        };
        let a = at(fine);
        if t <= 0.0 || fine >= self.mips.len() {
            return a;
        }
        let b = at(fine + 1);
        std::array::from_fn(|k| a[k] * (1.0 - t) + b[k] * t)
    }
}

/// Bilinear, wrapping lookup in an `n` x `n` grid at texel coordinates `(x, y)`.
#[inline]
fn bilinear(grid: &[[f32; 3]], n: usize, x: f32, y: f32) -> [f32; 3] {
    let size = n as f32;
    // Wrap with floor rather than `rem_euclid` (fmod), which dominated the lookup.
    let (x, y) = (x - (x / size).floor() * size, y - (y / size).floor() * size);
    let (x0, y0) = (x.floor() as usize % n, y.floor() as usize % n);
    let (x1, y1) = ((x0 + 1) % n, (y0 + 1) % n);
    let (fx, fy) = (x - x.floor(), y - y.floor());
    let p = |xx: usize, yy: usize| grid[yy * n + xx];
    let (a, b, c, d) = (p(x0, y0), p(x1, y0), p(x0, y1), p(x1, y1));
    std::array::from_fn(|k| (a[k] * (1.0 - fx) + b[k] * fx) * (1.0 - fy) + (c[k] * (1.0 - fx) + d[k] * fx) * fy)
}

/// The kinds of surface the scenes use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TextureKind {
    FloorTiles,
    Concrete,
    FloorMarking,
    Wallpaper,
    BareWhite,
    Poster,
    Wood,
    Books,
    Metal,
    PlantTray,
    Cardboard,
    Cloth([u8; 3]),
    /// A garment with a woven or printed pattern in two colours: ORB finds corners on it, as on
    /// the checked and striped shirts of TUM's walking sequences (plain cloth has almost none).
    PatternedCloth {
        base: [u8; 3],
        accent: [u8; 3],
        pattern: ClothPattern,
    },
    Skin,
    RobotBody,
    Screen,
}

/// The patterns of [`TextureKind::PatternedCloth`]; `period` is the repeats per metre (an
/// integer, so the 1-m texture tiles seamlessly).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClothPattern {
    /// Horizontal stripes.
    Stripes { period: u8 },
    /// Stripes both ways, darker where they cross (tartan, flannel shirts).
    Plaid { period: u8 },
    /// A checkerboard (gingham).
    Checks { period: u8 },
    /// A plain garment with printed shapes on it (logos, lettering).
    Print,
}

/// Smooth value noise in [0, 1] on a periodic lattice of `cells` per side (tiles seamlessly).
struct Noise {
    cells: usize,
    values: Vec<f32>,
}

impl Noise {
    fn new(rng: &mut ChaCha8Rng, cells: usize) -> Self {
        Noise {
            cells,
            values: (0..cells * cells).map(|_| rng.gen::<f32>()).collect(),
        }
    }

    fn at(&self, x: f32, y: f32) -> f32 {
        let n = self.cells;
        let (fx, fy) = (x * n as f32, y * n as f32);
        let (x0, y0) = (fx.floor() as isize, fy.floor() as isize);
        let (tx, ty) = (fx - x0 as f32, fy - y0 as f32);
        let s = |t: f32| t * t * (3.0 - 2.0 * t);
        let (sx, sy) = (s(tx), s(ty));
        let g = |i: isize, j: isize| {
            self.values[(j.rem_euclid(n as isize) as usize) * n + i.rem_euclid(n as isize) as usize]
        };
        let a = g(x0, y0) * (1.0 - sx) + g(x0 + 1, y0) * sx;
        let b = g(x0, y0 + 1) * (1.0 - sx) + g(x0 + 1, y0 + 1) * sx;
        a * (1.0 - sy) + b * sy
    }
}

/// Fractal noise (octaves of value noise) in about [0, 1].
fn fbm(octaves: &[Noise], x: f32, y: f32) -> f32 {
    let mut sum = 0.0;
    let mut amp = 0.5;
    let mut norm = 0.0;
    for o in octaves {
        sum += amp * o.at(x, y);
        norm += amp;
        amp *= 0.5;
    }
    sum / norm
}

fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    std::array::from_fn(|k| a[k] * (1.0 - t) + b[k] * t)
}

fn scale(c: [f32; 3], s: f32) -> [f32; 3] {
    c.map(|v| (v * s).clamp(0.0, 255.0))
}

fn rand_colour(rng: &mut ChaCha8Rng) -> [f32; 3] {
    [
        rng.gen_range(20.0..235.0),
        rng.gen_range(20.0..235.0),
        rng.gen_range(20.0..235.0),
    ]
}

/// Generate a texture of `kind`, deterministic for `seed`.
pub fn generate(kind: TextureKind, seed: u64) -> Texture {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let size = 256usize;
    let octaves: Vec<Noise> = [4usize, 8, 16, 32, 64]
        .iter()
        .map(|&c| Noise::new(&mut rng, c))
        .collect();
    let mut rgb = vec![[0.0f32; 3]; size * size];
    let metres;
    // Shapes painted on top for posters, books, labels, robot panels.
    let mut rects: Vec<(f32, f32, f32, f32, [f32; 3])> = Vec::new();
    match kind {
        TextureKind::Poster => {
            metres = 1.0;
            for _ in 0..60 {
                let (x, y) = (rng.gen::<f32>(), rng.gen::<f32>());
                let (w, h) = (rng.gen_range(0.03..0.35), rng.gen_range(0.02..0.3));
                rects.push((x, y, w, h, rand_colour(&mut rng)));
            }
        }
        TextureKind::Books => {
            metres = 1.0;
            let mut x = 0.0;
            while x < 1.0 {
                let w = rng.gen_range(0.02..0.06);
                rects.push((x, rng.gen_range(0.0..0.25), w, 1.0, rand_colour(&mut rng)));
                x += w;
            }
        }
        TextureKind::Cardboard => {
            metres = 0.6;
            // A white label with a barcode.
            rects.push((0.15, 0.2, 0.5, 0.3, [235.0, 235.0, 230.0]));
            let mut x = 0.18;
            while x < 0.6 {
                let w = rng.gen_range(0.004..0.015);
                rects.push((x, 0.3, w, 0.15, [20.0, 20.0, 20.0]));
                x += w + rng.gen_range(0.004..0.015);
            }
        }
        TextureKind::RobotBody => {
            metres = 1.0;
            for k in 0..6 {
                rects.push((0.05 + 0.16 * k as f32, 0.1, 0.08, 0.25, [30.0, 30.0, 35.0]));
            }
            rects.push((0.1, 0.55, 0.6, 0.12, [240.0, 240.0, 240.0]));
            for _ in 0..12 {
                rects.push((
                    rng.gen_range(0.1..0.7),
                    rng.gen_range(0.57..0.64),
                    0.02,
                    0.05,
                    [10.0, 10.0, 10.0],
                ));
            }
        }
        TextureKind::Screen => {
            metres = 0.6;
            for _ in 0..25 {
                rects.push((
                    rng.gen_range(0.05..0.9),
                    rng.gen_range(0.05..0.9),
                    rng.gen_range(0.02..0.2),
                    rng.gen_range(0.01..0.05),
                    rand_colour(&mut rng),
                ));
            }
        }
        TextureKind::PatternedCloth {
            accent,
            pattern: ClothPattern::Print,
            ..
        } => {
            metres = 1.0;
            let accent = accent.map(f32::from);
            for k in 0..80 {
                let colour = if k % 3 == 0 { rand_colour(&mut rng) } else { accent };
                let (w, h) = (rng.gen_range(0.01..0.08), rng.gen_range(0.01..0.05));
                rects.push((rng.gen::<f32>(), rng.gen::<f32>(), w, h, colour));
            }
        }
        TextureKind::FloorTiles | TextureKind::Concrete | TextureKind::FloorMarking => metres = 2.0,
        TextureKind::PlantTray => {
            metres = 0.6;
            for _ in 0..40 {
                let c = [
                    rng.gen_range(40.0..90.0),
                    rng.gen_range(120.0..210.0),
                    rng.gen_range(30.0..80.0),
                ];
                let s = rng.gen_range(0.03..0.09);
                rects.push((rng.gen::<f32>(), rng.gen::<f32>(), s, s, c));
            }
        }
        _ => metres = 1.0,
    }
    for y in 0..size {
        for x in 0..size {
            let (u, v) = (x as f32 / size as f32, y as f32 / size as f32);
            let n = fbm(&octaves, u, v);
            let fine = octaves[4].at(u, v);
            let mut c = match kind {
                TextureKind::FloorTiles => {
                    let grout = (u * 4.0).fract() < 0.03 || (v * 4.0).fract() < 0.03;
                    let tile = octaves[0].at((u * 4.0).floor() / 4.0 + 0.01, (v * 4.0).floor() / 4.0 + 0.01);
                    if grout {
                        [70.0, 70.0, 75.0]
                    } else {
                        scale([185.0, 170.0, 150.0], 0.75 + 0.35 * tile + 0.25 * (n - 0.5))
                    }
                }
                TextureKind::Concrete => scale([150.0, 150.0, 145.0], 0.7 + 0.6 * n),
                TextureKind::FloorMarking => {
                    let stripe = (v * 2.0).fract() < 0.08
                        || ((u * 6.0).fract() < 0.5 && (v * 2.0).fract() > 0.46 && (v * 2.0).fract() < 0.5);
                    if stripe {
                        scale([230.0, 190.0, 30.0], 0.85 + 0.3 * fine)
                    } else {
                        scale([140.0, 140.0, 135.0], 0.7 + 0.6 * n)
                    }
                }
                TextureKind::Wallpaper => {
                    let motif = ((u * 10.0).fract() - 0.5).abs() < 0.12 && ((v * 10.0).fract() - 0.5).abs() < 0.12;
                    let base = scale([200.0, 190.0, 170.0], 0.8 + 0.4 * n);
                    if motif {
                        scale([120.0, 90.0, 80.0], 0.8 + 0.4 * fine)
                    } else {
                        base
                    }
                }
                TextureKind::BareWhite => scale([242.0, 242.0, 240.0], 0.995 + 0.01 * fine),
                TextureKind::Poster | TextureKind::Screen => scale([225.0, 225.0, 220.0], 0.9 + 0.2 * n),
                TextureKind::Wood => {
                    let grain = ((v * 40.0 + 6.0 * n).sin() * 0.5 + 0.5) * 0.3;
                    scale([150.0, 100.0, 60.0], 0.75 + grain + 0.2 * fine)
                }
                TextureKind::Books => scale([60.0, 50.0, 40.0], 0.8 + 0.4 * n),
                TextureKind::Metal => scale(
                    [160.0, 165.0, 170.0],
                    0.75 + 0.3 * octaves[1].at(u * 0.2, v) + 0.2 * fine,
                ),
                TextureKind::PlantTray => scale([70.0, 50.0, 35.0], 0.6 + 0.8 * n),
                TextureKind::Cardboard => scale([185.0, 145.0, 95.0], 0.8 + 0.35 * n),
                TextureKind::Cloth(c) => {
                    let folds = 0.85 + 0.3 * octaves[1].at(u, v * 0.3);
                    scale([c[0] as f32, c[1] as f32, c[2] as f32], folds + 0.15 * (fine - 0.5))
                }
                TextureKind::PatternedCloth { base, accent, pattern } => {
                    let folds = 0.85 + 0.3 * octaves[1].at(u, v * 0.3);
                    let (base, accent) = (base.map(f32::from), accent.map(f32::from));
                    let band = |a: f32, period: u8| (a * f32::from(period)).fract() < 0.4;
                    let c = match pattern {
                        ClothPattern::Stripes { period } => {
                            if band(v, period) {
                                accent
                            } else {
                                base
                            }
                        }
                        ClothPattern::Plaid { period } => match (band(u, period), band(v, period)) {
                            (true, true) => scale(accent, 0.6),
                            (true, false) | (false, true) => mix(base, accent, 0.6),
                            (false, false) => base,
                        },
                        ClothPattern::Checks { period } => {
                            let cell = |a: f32| (a * f32::from(period)).floor() as i32;
                            if (cell(u) + cell(v)).rem_euclid(2) == 0 {
                                accent
                            } else {
                                base
                            }
                        }
                        ClothPattern::Print => base,
                    };
                    scale(c, folds + 0.15 * (fine - 0.5))
                }
                TextureKind::Skin => scale([220.0, 170.0, 140.0], 0.85 + 0.25 * n),
                TextureKind::RobotBody => scale([235.0, 120.0, 30.0], 0.8 + 0.3 * n),
            };
            for &(rx, ry, rw, rh, colour) in &rects {
                let inside = |a: f32, lo: f32, len: f32| {
                    let d = (a - lo).rem_euclid(1.0);
                    d < len
                };
                if inside(u, rx, rw) && inside(v, ry, rh) {
                    c = mix(colour, scale(colour, 0.8 + 0.4 * fine), 0.5);
                }
            }
            rgb[y * size + x] = c;
        }
    }
    Texture::new(size, metres, rgb)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn textures_are_deterministic_and_tile() {
        let a = generate(TextureKind::Poster, 5);
        let b = generate(TextureKind::Poster, 5);
        assert_eq!(a.rgb, b.rgb);
        assert_ne!(a.rgb, generate(TextureKind::Poster, 6).rgb);
        let p = a.sample(0.25, 0.5);
        let q = a.sample(0.25 + a.metres, 0.5 - 2.0 * a.metres);
        for k in 0..3 {
            assert!((p[k] - q[k]).abs() < 1e-2, "wraps");
        }
    }

    /// Texels whose right or lower neighbour differs by more than 40 grey levels: the edges an
    /// ORB corner needs.
    fn edge_share(t: &Texture) -> f64 {
        let luma = |c: [f32; 3]| 0.299 * c[0] + 0.587 * c[1] + 0.114 * c[2];
        let n = t.size;
        let edges = (0..n * n)
            .filter(|&i| {
                let (x, y) = (i % n, i / n);
                let here = luma(t.rgb[i]);
                let right = luma(t.rgb[y * n + (x + 1) % n]);
                let below = luma(t.rgb[((y + 1) % n) * n + x]);
                (here - right).abs() > 40.0 || (here - below).abs() > 40.0
            })
            .count();
        edges as f64 / (n * n) as f64
    }

    #[test]
    fn patterned_cloth_has_edges_where_plain_cloth_has_none() {
        let plain = generate(TextureKind::Cloth([40, 60, 160]), 3);
        assert_eq!(edge_share(&plain), 0.0);
        for pattern in [
            ClothPattern::Stripes { period: 12 },
            ClothPattern::Plaid { period: 9 },
            ClothPattern::Checks { period: 20 },
            ClothPattern::Print,
        ] {
            let t = generate(
                TextureKind::PatternedCloth {
                    base: [40, 60, 160],
                    accent: [230, 230, 200],
                    pattern,
                },
                3,
            );
            let share = edge_share(&t);
            assert!(share > 0.01, "{pattern:?}: {share}");
        }
    }

    #[test]
    fn the_bare_wall_is_nearly_uniform_and_posters_are_not() {
        let spread = |t: &Texture| {
            let g: Vec<f32> = t.rgb.iter().map(|c| c[1]).collect();
            g.iter().cloned().fold(f32::MIN, f32::max) - g.iter().cloned().fold(f32::MAX, f32::min)
        };
        assert!(spread(&generate(TextureKind::BareWhite, 1)) < 4.0);
        assert!(spread(&generate(TextureKind::Poster, 1)) > 100.0);
    }

    /// A 256-texel texture over 1 m whose red channel is `f(x)` of the texel column.
    fn columns(f: impl Fn(usize) -> f32) -> Texture {
        let size = 256;
        Texture::new(size, 1.0, (0..size * size).map(|i| [f(i % size), 0.0, 0.0]).collect())
    }

    #[test]
    fn a_pixel_smaller_than_a_texel_samples_as_before() {
        let t = generate(TextureKind::Poster, 2);
        for (u, v) in [(0.1, 0.2), (0.77, 0.31), (-1.3, 4.9)] {
            assert_eq!(t.sample_footprint(u, v, 0.5 * t.metres / t.size as f32), t.sample(u, v));
        }
    }

    #[test]
    fn mip_levels_keep_a_ramp_where_it_is() {
        // A linear ramp's box average is its value at the box's centre, so at every level
        // the lookup must give the same value: a level that shifted its texels (the
        // (2^k - 1) / 2 offset left out) would move the image as the footprint grows.
        let t = columns(|x| x as f32);
        let u = 100.3 / 256.0;
        for footprint in [2.0f32, 3.0, 8.0, 11.0, 16.0] {
            let got = t.sample_footprint(u, 0.5, footprint / 256.0)[0];
            assert!((got - 100.3).abs() < 0.02, "footprint {footprint} texels: {got}");
        }
    }

    #[test]
    fn a_pixel_wider_than_the_pattern_sees_its_average_not_an_alias() {
        // Bars two texels wide, four to a period: a pixel eight texels across covers two
        // periods, so wherever it falls it sees half bar, half gap. A bilinear lookup at its
        // centre sees 0 or 255 depending on the sub-pixel position: the alias a real camera
        // does not have.
        let t = columns(|x| if x % 4 < 2 { 255.0 } else { 0.0 });
        let (mut lo, mut hi) = (f32::MAX, f32::MIN);
        let (mut alias_lo, mut alias_hi) = (f32::MAX, f32::MIN);
        for k in 0..64 {
            let u = (50.0 + k as f32 / 16.0) / 256.0;
            let m = t.sample_footprint(u, 0.5, 8.0 / 256.0)[0];
            let b = t.sample(u, 0.5)[0];
            (lo, hi) = (lo.min(m), hi.max(m));
            (alias_lo, alias_hi) = (alias_lo.min(b), alias_hi.max(b));
        }
        assert!(
            (lo - 127.5).abs() < 1.0 && (hi - 127.5).abs() < 1.0,
            "mip-mapped: {lo}..{hi}"
        );
        assert!(alias_lo < 1.0 && alias_hi > 254.0, "bilinear: {alias_lo}..{alias_hi}");
    }

    #[test]
    fn the_coarsest_level_is_the_texture_mean() {
        let t = generate(TextureKind::PlantTray, 4);
        let mean = t.rgb.iter().map(|c| c[1] as f64).sum::<f64>() / t.rgb.len() as f64;
        let far = t.sample_footprint(0.3, 0.3, 1000.0 * t.metres)[1] as f64;
        assert!((far - mean).abs() < 0.01, "{far} against {mean}");
    }
}
