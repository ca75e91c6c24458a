//! Telling a dynamic object's pixels from the background inside its detection box, by depth:
//! the object fills the box's near side, the background lies behind it. Used by the dense
//! mapper (pixels) and by the SLAM front end's `box-depth` feature filter (keypoints).

/// How far behind the object's near surface a reading must be to count as background (a person
/// is 0.2-0.5 m deep).
pub const OBJECT_DEPTH: f32 = 0.5;

/// The object's depth in box `b` (`x0 y0 x1 y1`, pixels): the median of the nearest third of
/// its valid readings (sampled every other pixel), or `None` with fewer than 10 of them.
pub fn object_depth(b: &[f32; 4], depth: &[f32], width: usize, height: usize) -> Option<f32> {
    object_depth_outside(b, &[], depth, width, height)
}

/// [`object_depth`] over the readings of `b` that lie in none of the boxes `exclude`.
fn object_depth_outside(b: &[f32; 4], exclude: &[[f32; 4]], depth: &[f32], width: usize, height: usize) -> Option<f32> {
    let (x0, y0) = (b[0].max(0.0) as usize, b[1].max(0.0) as usize);
    let (x1, y1) = (
        (b[2].max(0.0) as usize).min(width),
        (b[3].max(0.0) as usize).min(height),
    );
    let excluded = |x: usize, y: usize| {
        let (x, y) = (x as f32, y as f32);
        exclude.iter().any(|o| x >= o[0] && x < o[2] && y >= o[1] && y < o[3])
    };
    let mut values: Vec<f32> = (y0..y1)
        .step_by(2)
        .flat_map(|y| (x0..x1).step_by(2).map(move |x| (x, y)))
        .filter(|&(x, y)| !excluded(x, y))
        .map(|(x, y)| depth[y * width + x])
        .filter(|d| d.is_finite() && *d > 0.0)
        .collect();
    if values.len() < 10 {
        return None;
    }
    values.sort_by(f32::total_cmp);
    let near = &values[..values.len().div_ceil(3)];
    Some(near[near.len() / 2])
}

/// Per box, the depth beyond which a reading inside it is background (`None`: the whole box
/// is the object, as when it has too few valid readings). Where boxes overlap, a box's object
/// depth is taken from its pixels outside the other boxes: otherwise a nearer person covering
/// part of a farther one's box would become its "object", and the farther person would pass
/// as background.
pub fn background_limits(boxes: &[[f32; 4]], depth: &[f32], width: usize, height: usize) -> Vec<Option<f32>> {
    boxes
        .iter()
        .enumerate()
        .map(|(i, b)| {
            let overlapping: Vec<[f32; 4]> = boxes
                .iter()
                .enumerate()
                .filter(|&(j, o)| j != i && o[0] < b[2] && b[0] < o[2] && o[1] < b[3] && b[1] < o[3])
                .map(|(_, o)| *o)
                .collect();
            let own = if overlapping.is_empty() {
                None
            } else {
                object_depth_outside(b, &overlapping, depth, width, height)
            };
            own.or_else(|| object_depth(b, depth, width, height))
                .map(|d| d + OBJECT_DEPTH)
        })
        .collect()
}

/// The bottom share of every dynamic box that counts as object whatever its depth: a person's
/// lower legs and feet. Depth cannot separate them: they stand at the floor's depth, and a
/// seated person's shins lie 0.5-0.75 m behind the knees, past the object depth and cut off
/// from the body by the chair's seat. Let through to SLAM, they were all of `box-depth`'s
/// inliers on people with exact boxes (suite sitting halfsphere: 2,065, every one in the
/// bottom fifth of a box), more than `box` keeps; and a seated person moves them when standing
/// up (a 2-cm jump of one frame, traced to one shin corner matched at four pyramid levels).
/// With this share, the inliers on people fall below `box`'s on 21 of 22 sitting sequences,
/// ATE unchanged (docs/BENCHMARKS.md). The dense map's `box-depth` masking drops them too:
/// walking feet would leave their trail on the floor.
pub const FEET_SHARE: f32 = 0.25;

/// Whether pixel (x, y) with depth `z` lies on a dynamic object: inside a box and either in
/// its bottom [`FEET_SHARE`] or not clearly behind its object (`limits` from
/// [`background_limits`], or all `None` for whole boxes).
pub fn on_object(x: f32, y: f32, z: f32, boxes: &[[f32; 4]], limits: &[Option<f32>]) -> bool {
    boxes.iter().zip(limits).any(|(b, limit)| {
        let inside = x >= b[0] && x < b[2] && y >= b[1] && y < b[3];
        inside && (y >= feet_row(b) || !is_background(z, *limit))
    })
}

/// The first pixel row of box `b`'s [`FEET_SHARE`] band (callers pass whole pixels, so the
/// band starts at the row it begins in).
fn feet_row(b: &[f32; 4]) -> f32 {
    (b[3] - FEET_SHARE * (b[3] - b[1])).floor()
}

/// Whether a reading `z` lies clearly behind its box's object (`limit` from
/// [`background_limits`]; `None`: the whole box is the object).
fn is_background(z: f32, limit: Option<f32>) -> bool {
    z.is_finite() && z > 0.0 && limit.is_some_and(|l| z > l)
}

/// [`on_object`] for every pixel of a `width` x `height` depth image at once: `out` (one byte a
/// pixel, zeroed by the caller or holding earlier objects) gets 1 where a pixel is on an
/// object. Each box's own pixels are visited once, its feet row found once (a pixel lies on an
/// object when any box containing it says so, so the boxes' verdicts are OR-ed): the same
/// pixels as [`on_object`] asked pixel by pixel, which re-tests every box at every pixel.
pub fn mark_objects(
    boxes: &[[f32; 4]],
    limits: &[Option<f32>],
    depth: &[f32],
    width: usize,
    height: usize,
    out: &mut [u8],
) {
    // Whole pixels x with b0 <= x < b2: from ceil(b0) up to ceil(b2), inside the image.
    let span = |lo: f32, hi: f32, n: usize| (lo.max(0.0).ceil() as usize).min(n)..(hi.max(0.0).ceil() as usize).min(n);
    for (b, limit) in boxes.iter().zip(limits) {
        let feet = feet_row(b);
        let xs = span(b[0], b[2], width);
        for y in span(b[1], b[3], height) {
            let row = y * width;
            let (dst, src) = (
                &mut out[row + xs.start..row + xs.end],
                &depth[row + xs.start..row + xs.end],
            );
            if y as f32 >= feet {
                dst.fill(1);
                continue;
            }
            for (o, &z) in dst.iter_mut().zip(src) {
                if !is_background(z, *limit) {
                    *o = 1;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_near_cluster_is_the_object() {
        let (w, h) = (40, 40);
        // Background wall at 4 m, a person at 1.5 m filling the left half of the box.
        let mut depth = vec![4.0f32; w * h];
        for y in 0..h {
            for x in 10..20 {
                depth[y * w + x] = 1.5;
            }
        }
        let b = [[10.0, 0.0, 30.0, 40.0]];
        let limits = background_limits(&b, &depth, w, h);
        assert_eq!(limits, vec![Some(2.0)]);
        assert!(on_object(12.0, 5.0, 1.5, &b, &limits));
        assert!(!on_object(25.0, 5.0, 4.0, &b, &limits));
        assert!(
            on_object(25.0, 5.0, 0.0, &b, &limits),
            "no depth inside a box: the object"
        );
        assert!(!on_object(35.0, 5.0, 1.5, &b, &limits), "outside the box");
        assert!(on_object(25.0, 5.0, 4.0, &b, &[None]), "whole box");
        // The bottom quarter (rows 30..40): the legs, at the floor's depth, are the object.
        assert!(on_object(25.0, 31.0, 4.0, &b, &limits), "the feet band");
        assert!(!on_object(25.0, 29.0, 4.0, &b, &limits), "above it");
    }

    #[test]
    fn marking_every_pixel_at_once_equals_asking_pixel_by_pixel() {
        use rand::{Rng, SeedableRng};
        let (w, h) = (97, 61);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        for _ in 0..50 {
            let depth: Vec<f32> = (0..w * h)
                .map(|_| match rng.gen_range(0..10) {
                    0 => 0.0,
                    1 => f32::NAN,
                    _ => rng.gen_range(0.5..6.0),
                })
                .collect();
            // Fractional, overlapping boxes, some reaching past the image.
            let boxes: Vec<[f32; 4]> = (0..rng.gen_range(1..5))
                .map(|_| {
                    let (x0, y0) = (rng.gen_range(-10.0..90.0f32), rng.gen_range(-10.0..55.0f32));
                    [x0, y0, x0 + rng.gen_range(1.0..40.0), y0 + rng.gen_range(1.0..40.0)]
                })
                .collect();
            let limits: Vec<Option<f32>> = boxes
                .iter()
                .map(|_| rng.gen_bool(0.8).then(|| rng.gen_range(1.0..5.0)))
                .collect();
            let mut fast = vec![0u8; w * h];
            mark_objects(&boxes, &limits, &depth, w, h, &mut fast);
            for y in 0..h {
                for x in 0..w {
                    let slow = on_object(x as f32, y as f32, depth[y * w + x], &boxes, &limits);
                    assert_eq!(fast[y * w + x] == 1, slow, "pixel ({x}, {y}), boxes {boxes:?}");
                }
            }
        }
    }

    #[test]
    fn a_nearer_person_in_a_farther_ones_box_is_not_its_object() {
        let (w, h) = (60, 40);
        // Wall at 6 m; person A at 3 m in x 30..40 (box 25..45); person B at 1 m in x 10..30
        // (box 8..32), overlapping A's box on x 25..32.
        let mut depth = vec![6.0f32; w * h];
        for y in 0..h {
            for x in 30..40 {
                depth[y * w + x] = 3.0;
            }
            for x in 10..30 {
                depth[y * w + x] = 1.0;
            }
        }
        let boxes = [[25.0, 0.0, 45.0, 40.0], [8.0, 0.0, 32.0, 40.0]];
        let limits = background_limits(&boxes, &depth, w, h);
        assert_eq!(limits[0], Some(3.5), "A's own depth, not B's");
        assert!(on_object(35.0, 5.0, 3.0, &boxes, &limits));
        assert!(!on_object(42.0, 5.0, 6.0, &boxes, &limits));
    }
}
