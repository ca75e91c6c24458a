//! Keypoint orientation by the intensity centroid of a circular patch of radius 15 (Rosin; ORB),
//! computed as ORB-SLAM's `IC_Angle`, on the level image before smoothing.

use crate::{GrayImage, HALF_PATCH_SIZE};

/// `umax[v]`: half-width of the circular patch at row offset `v`, made symmetric as ORB-SLAM does.
pub fn circular_patch_extents() -> [i32; HALF_PATCH_SIZE + 1] {
    let hp = HALF_PATCH_SIZE as f64;
    let mut umax = [0i32; HALF_PATCH_SIZE + 1];
    let vmax = (hp * 2f64.sqrt() / 2.0 + 1.0).floor() as usize;
    let vmin = (hp * 2f64.sqrt() / 2.0).ceil() as usize;
    for (v, u) in umax.iter_mut().enumerate().take(vmax + 1) {
        *u = (hp * hp - (v * v) as f64).sqrt().round() as i32;
    }
    let mut v0 = 0usize;
    let mut v = HALF_PATCH_SIZE;
    while v >= vmin {
        while umax[v0] == umax[v0 + 1] {
            v0 += 1;
        }
        umax[v] = v0 as i32;
        v0 += 1;
        v -= 1;
    }
    umax
}

/// Orientation in degrees, `[0, 360)`, of the patch centred at integer pixel `(x, y)`.
#[inline(always)]
pub fn ic_angle(img: &GrayImage, x: usize, y: usize, umax: &[i32; HALF_PATCH_SIZE + 1]) -> f32 {
    let w = img.width;
    let hp = HALF_PATCH_SIZE;
    let d = &img.data;
    // Weights -15..=15, sliced to each row's half-width below.
    const U: [i32; 2 * HALF_PATCH_SIZE + 1] = {
        let mut u = [0i32; 2 * HALF_PATCH_SIZE + 1];
        let mut i = 0;
        while i < u.len() {
            u[i] = i as i32 - HALF_PATCH_SIZE as i32;
            i += 1;
        }
        u
    };
    let centre_row = &d[y * w + x - hp..y * w + x + hp + 1];
    let mut m10: i32 = centre_row.iter().zip(&U).map(|(&p, &u)| u * p as i32).sum();
    let mut m01: i32 = 0;
    for v in 1..=hp {
        let r = umax[v] as usize;
        let plus = &d[(y + v) * w + x - r..(y + v) * w + x + r + 1];
        let minus = &d[(y - v) * w + x - r..(y - v) * w + x + r + 1];
        let u = &U[hp - r..hp + r + 1];
        let mut v_sum = 0i32;
        for ((&p, &m), &uu) in plus.iter().zip(minus).zip(u) {
            let (p, m) = (p as i32, m as i32);
            v_sum += p - m;
            m10 += uu * (p + m);
        }
        m01 += v as i32 * v_sum;
    }
    let mut a = (m01 as f32).atan2(m10 as f32).to_degrees();
    if a < 0.0 {
        a += 360.0;
    }
    if a >= 360.0 {
        a -= 360.0;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patch_extents_match_orbslam() {
        // ORB-SLAM's umax for HALF_PATCH_SIZE 15.
        assert_eq!(
            circular_patch_extents(),
            [15, 15, 15, 15, 14, 14, 14, 13, 13, 12, 11, 10, 9, 8, 6, 3]
        );
    }

    #[test]
    fn angle_points_to_the_bright_side() {
        let mut img = GrayImage::new(41, 41);
        for y in 0..41 {
            for x in 0..41 {
                img.data[y * 41 + x] = if x > 20 { 200 } else { 10 };
            }
        }
        let umax = circular_patch_extents();
        let a = ic_angle(&img, 20, 20, &umax);
        assert!(!(1.0..=359.0).contains(&a), "bright to the right: {a}");
        for v in img.data.iter_mut().enumerate() {
            *v.1 = if v.0 / 41 > 20 { 200 } else { 10 };
        }
        assert!(
            (ic_angle(&img, 20, 20, &umax) - 90.0).abs() < 1.0,
            "bright below (y down)"
        );
    }
}
