//! Drawing keypoints for people to look at: a circle of the described patch's size and a radius
//! along the orientation, coloured by pyramid level.

use crate::KeyPoint;
use image::{Rgb, RgbImage};

const LEVEL_COLOURS: [[u8; 3]; 8] = [
    [255, 40, 40],
    [255, 160, 0],
    [230, 230, 0],
    [60, 220, 60],
    [0, 200, 220],
    [40, 100, 255],
    [170, 60, 255],
    [255, 60, 200],
];

fn put(img: &mut RgbImage, x: i32, y: i32, c: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, c);
    }
}

fn line(img: &mut RgbImage, (x0, y0): (f32, f32), (x1, y1): (f32, f32), c: Rgb<u8>) {
    let steps = (x1 - x0).abs().max((y1 - y0).abs()).ceil().max(1.0) as i32;
    for s in 0..=steps {
        let t = s as f32 / steps as f32;
        put(
            img,
            (x0 + t * (x1 - x0)).round() as i32,
            (y0 + t * (y1 - y0)).round() as i32,
            c,
        );
    }
}

fn circle(img: &mut RgbImage, cx: f32, cy: f32, r: f32, c: Rgb<u8>) {
    let n = ((2.0 * std::f32::consts::PI * r).ceil() as usize).max(8);
    for k in 0..n {
        let a = k as f32 / n as f32 * 2.0 * std::f32::consts::PI;
        put(
            img,
            (cx + r * a.cos()).round() as i32,
            (cy + r * a.sin()).round() as i32,
            c,
        );
    }
}

/// A copy of `img` with `keypoints` drawn on it.
pub fn draw_keypoints(img: &RgbImage, keypoints: &[KeyPoint]) -> RgbImage {
    let mut out = img.clone();
    for kp in keypoints {
        let c = Rgb(LEVEL_COLOURS[kp.level as usize % LEVEL_COLOURS.len()]);
        let r = kp.size / 2.0;
        circle(&mut out, kp.x, kp.y, r, c);
        let a = kp.angle.to_radians();
        line(&mut out, (kp.x, kp.y), (kp.x + r * a.cos(), kp.y + r * a.sin()), c);
    }
    out
}
