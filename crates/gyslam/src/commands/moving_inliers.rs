//! How many of tracking's inliers lie on moving objects, by the simulator's exact instance
//! masks: the dynamic filter's own measure (GY-SLAM's claim is that features on moving objects
//! never reach pose estimation), free of the run-to-run noise of ATE.
//!
//! A simulator sequence (`gyslam sim`) carries `masks/<rgb file name>` (16-bit instance ids per
//! pixel, 0 = background) and `instances.txt` (`id class dynamic` per line). Sequences without
//! them (real TUM data) get no figure. The masks are read after the run, so the per-frame
//! timings do not include them.

use std::collections::HashSet;
use std::path::Path;

use gy_io::TumSequence;
use serde::Serialize;

/// Tracking inliers on moving objects over a run.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct MovingInlierStats {
    /// Tracked frames whose mask was read.
    pub frames: usize,
    /// Inlier matches in those frames.
    pub inliers: usize,
    /// Of those, the ones whose keypoint lies on a moving instance.
    pub on_moving: usize,
    /// `on_moving / inliers`.
    pub share: f64,
    /// Of the others, the ones within [`RIM`] pixels of a moving instance: corners that a moving
    /// silhouette forms against the background behind it. The keypoint's pixel is static, but
    /// where the corner lies is decided by the object's outline, so it moves with the object
    /// (a detector's box drawn tight on the object lets these through).
    pub at_moving_rim: usize,
}

/// How far from a moving instance's pixel an inlier counts as on its rim: FAST's circle has a
/// radius of 3 pixels, so a corner that the outline makes lies within 3 pixels of it.
pub const RIM: i64 = 3;

/// The simulator's per-sequence instance list: its presence is what marks a sequence as one
/// `gyslam sim` made.
const INSTANCES_FILE: &str = "instances.txt";

/// Whether the sequence at `root` is a simulated one (it carries `instances.txt`).
pub fn is_simulated(root: &Path) -> bool {
    root.join(INSTANCES_FILE).is_file()
}

/// The ids of the moving instances, from `instances.txt`; `None` when the file is absent.
/// A line that does not read as `id class dynamic` is an error naming the file and line.
pub fn moving_instances(path: &Path) -> Result<Option<HashSet<u16>>, String> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(format!("{}: {e}", path.display())),
    };
    let mut moving = HashSet::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split_whitespace().collect();
        let parsed = match fields.as_slice() {
            [id, _class, dynamic] => id.parse::<u16>().ok().zip(dynamic.parse::<u8>().ok()),
            _ => None,
        };
        match parsed {
            Some((id, dynamic)) if dynamic <= 1 => {
                if dynamic == 1 {
                    moving.insert(id);
                }
            }
            _ => {
                return Err(format!(
                    "{}:{}: expected `id class dynamic` (dynamic 0 or 1), got `{line}`",
                    path.display(),
                    n + 1
                ))
            }
        }
    }
    Ok(Some(moving))
}

/// Count `inliers` (per frame index: the tracked keypoints' pixels) on the moving instances of
/// `sequence`'s masks. `None` without `instances.txt`; frames whose mask is missing or
/// unreadable are left out (`frames` counts those read).
pub fn count(
    sequence: &TumSequence,
    inliers: &[(usize, Vec<(f32, f32)>)],
) -> Result<Option<MovingInlierStats>, String> {
    let Some(moving) = moving_instances(&sequence.root.join(INSTANCES_FILE))? else {
        return Ok(None);
    };
    let mut stats = MovingInlierStats {
        frames: 0,
        inliers: 0,
        on_moving: 0,
        share: 0.0,
        at_moving_rim: 0,
    };
    for (index, pixels) in inliers {
        let Some(name) = sequence.frames.get(*index).and_then(|f| f.rgb.file_name()) else {
            continue;
        };
        let path = sequence.root.join("masks").join(name);
        let Ok(mask) = image::open(&path).map(|m| m.into_luma16()) else {
            continue;
        };
        stats.frames += 1;
        stats.inliers += pixels.len();
        let (w, h) = (mask.width() as i64, mask.height() as i64);
        let moving_at = |x: i64, y: i64| {
            (0..w).contains(&x) && (0..h).contains(&y) && moving.contains(&mask.get_pixel(x as u32, y as u32)[0])
        };
        for &(x, y) in pixels {
            let (xi, yi) = (x.round() as i64, y.round() as i64);
            if moving_at(xi, yi) {
                stats.on_moving += 1;
            } else if (-RIM..=RIM).any(|dy| (-RIM..=RIM).any(|dx| moving_at(xi + dx, yi + dy))) {
                stats.at_moving_rim += 1;
            }
        }
    }
    if stats.frames == 0 {
        return Ok(None);
    }
    stats.share = stats.on_moving as f64 / stats.inliers.max(1) as f64;
    Ok(Some(stats))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn instances_are_read_and_bad_lines_name_their_place() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("instances.txt");
        assert_eq!(moving_instances(&path), Ok(None), "no file: no figure");
        std::fs::write(&path, "# instance_id class dynamic\n1 2 0\n2 0 1\n\n7 1 1\n").unwrap();
        assert_eq!(moving_instances(&path), Ok(Some(HashSet::from([2, 7]))));
        std::fs::write(&path, "1 2 0\n2 0 yes\n").unwrap();
        let err = moving_instances(&path).unwrap_err();
        assert!(err.contains("instances.txt:2"), "{err}");
    }

    #[test]
    fn inliers_on_moving_pixels_are_counted() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path();
        std::fs::create_dir_all(root.join("masks")).unwrap();
        std::fs::create_dir_all(root.join("rgb")).unwrap();
        std::fs::create_dir_all(root.join("depth")).unwrap();
        std::fs::write(root.join("instances.txt"), "1 2 0\n2 0 1\n").unwrap();
        // A 4x2 mask: a still package (1) on the left, a person (2) on the right.
        let mask = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(4, 2, vec![1u16, 0, 2, 2, 1, 0, 2, 2]).unwrap();
        mask.save(root.join("masks/0.000000.png")).unwrap();
        let mut rgb = String::new();
        let mut depth = String::new();
        for (t, name) in [(0.0, "0.000000.png"), (1.0, "1.000000.png")] {
            rgb.push_str(&format!("{t} rgb/{name}\n"));
            depth.push_str(&format!("{t} depth/{name}\n"));
        }
        std::fs::write(root.join("rgb.txt"), rgb).unwrap();
        std::fs::write(root.join("depth.txt"), depth).unwrap();
        let sequence = TumSequence::open(root, Default::default()).unwrap();
        // (1.0, 1.0), background one pixel from the person, and (0.2, 0.1), the still package
        // two pixels from it, are on its rim; (9, 9) is outside the image, 6 pixels from the
        // person's nearest pixel (3, 1): neither.
        let inliers = vec![
            (0, vec![(0.2, 0.1), (1.0, 1.0), (2.6, 0.4), (3.0, 1.2), (9.0, 9.0)]),
            // No mask for the second frame: left out.
            (1, vec![(0.0, 0.0)]),
        ];
        let stats = count(&sequence, &inliers).unwrap().unwrap();
        assert_eq!((stats.frames, stats.inliers, stats.on_moving), (1, 5, 2));
        assert_eq!(stats.at_moving_rim, 2);
        assert!((stats.share - 0.4).abs() < 1e-12);
    }
}
