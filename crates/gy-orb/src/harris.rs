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
    let r = (BLOCK / 2) as usize;
    // The 9x9 window the 7x7 block of 3x3 Sobel gradients reads.
    let rows: [&[u8]; 9] = std::array::from_fn(|k| {
        let yy = y + k - r - 1;
        &img.data[yy * w + x - r - 1..yy * w + x + r + 2]
    });
    // |Ix|, |Iy| <= 1020, so 49 products fit in i32.
    let (mut a, mut b, mut c) = (0i32, 0i32, 0i32);
    for j in 1..8 {
        let (up, mid, down) = (rows[j - 1], rows[j], rows[j + 1]);
        for i in 1..8 {
            let px = |row: &[u8], o: usize| row[o] as i32;
            let ix = (px(up, i + 1) - px(up, i - 1))
                + 2 * (px(mid, i + 1) - px(mid, i - 1))
                + (px(down, i + 1) - px(down, i - 1));
            let iy =
                (px(down, i - 1) - px(up, i - 1)) + 2 * (px(down, i) - px(up, i)) + (px(down, i + 1) - px(up, i + 1));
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
