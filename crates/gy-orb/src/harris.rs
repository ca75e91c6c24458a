//! Harris corner response over a 7x7 window of Sobel gradients, as OpenCV's ORB ranks FAST
//! corners (`HarrisResponses`, k = 0.04). It is far more stable under small viewpoint and
//! lighting changes than the FAST score, so the quadtree's "strongest per node" picks the same
//! corner in both images more often.

use crate::GrayImage;

pub const HARRIS_K: f32 = 0.04;
const BLOCK: isize = 7;

/// Harris response at integer pixel `(x, y)`, which must be at least 4 pixels from the border.
#[inline(always)]
pub fn harris_response(img: &GrayImage, x: usize, y: usize) -> f32 {
    let w = img.width;
    // Sobel separated: per row of the 9x9 window, the horizontal difference `dx` and the
    // horizontal smoothing `sx` of the 7 centre columns; then Ix = dx(up) + 2 dx + dx(down) and
    // Iy = sx(down) - sx(up). Half the arithmetic of 49 full 3x3 Sobels.
    let mut dx = [[0i32; 7]; 9];
    let mut sx = [[0i32; 7]; 9];
    for j in 0..9 {
        let yy = y + j - 4;
        let row = &img.data[yy * w + x - 4..yy * w + x + 5];
        for i in 0..7 {
            let (l, c, r) = (row[i] as i32, row[i + 1] as i32, row[i + 2] as i32);
            dx[j][i] = r - l;
            sx[j][i] = l + 2 * c + r;
        }
    }
    // |Ix|, |Iy| <= 1020, so 49 products fit in i32.
    let (mut a, mut b, mut c) = (0i32, 0i32, 0i32);
    for j in 1..8 {
        for i in 0..7 {
            let ix = dx[j - 1][i] + 2 * dx[j][i] + dx[j + 1][i];
            let iy = sx[j + 1][i] - sx[j - 1][i];
            a += ix * ix;
            b += iy * iy;
            c += ix * iy;
        }
    }
    // OpenCV's normalisation of the products: 1 / (4 * blockSize * 255)^2.
    let scale = 1.0 / ((4 * BLOCK * 255) as f64).powi(2);
    let (a, b, c) = (a as f64 * scale, b as f64 * scale, c as f64 * scale);
    ((a * b - c * c) - HARRIS_K as f64 * (a + b) * (a + b)) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 49 full 3x3 Sobels, as OpenCV's `HarrisResponses` writes it.
    fn reference(img: &GrayImage, x: usize, y: usize) -> f32 {
        let w = img.width as isize;
        let (mut a, mut b, mut c) = (0i64, 0i64, 0i64);
        for dy in -3isize..=3 {
            for dx in -3isize..=3 {
                let o = (y as isize + dy) * w + x as isize + dx;
                let p = |off: isize| img.data[(o + off) as usize] as i64;
                let ix = (p(-w + 1) - p(-w - 1)) + 2 * (p(1) - p(-1)) + (p(w + 1) - p(w - 1));
                let iy = (p(w - 1) - p(-w - 1)) + 2 * (p(w) - p(-w)) + (p(w + 1) - p(-w + 1));
                a += ix * ix;
                b += iy * iy;
                c += ix * iy;
            }
        }
        let s = 1.0 / ((4 * 7 * 255) as f64).powi(2);
        let (a, b, c) = (a as f64 * s, b as f64 * s, c as f64 * s);
        ((a * b - c * c) - HARRIS_K as f64 * (a + b) * (a + b)) as f32
    }

    #[test]
    fn separated_sobel_equals_the_full_one() {
        let img = crate::gray::noise_image(24, 20, 3);
        for y in 4..16 {
            for x in 4..20 {
                assert_eq!(harris_response(&img, x, y), reference(&img, x, y), "({x}, {y})");
            }
        }
    }

    #[test]
    fn corners_score_higher_than_edges_and_flats() {
        let mut img = GrayImage::new(30, 30);
        for y in 0..30 {
            for x in 0..30 {
                img.data[y * 30 + x] = if x >= 15 && y >= 15 {
                    200
                } else if x >= 15 {
                    100
                } else {
                    0
                };
            }
        }
        let corner = harris_response(&img, 15, 15);
        let edge = harris_response(&img, 15, 7);
        let flat = harris_response(&img, 6, 6);
        assert!(corner > edge && corner > 0.0, "{corner} {edge}");
        assert!(edge <= 0.0 && flat == 0.0, "{edge} {flat}");
    }
}
