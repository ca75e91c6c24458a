//! gyslam's own `KeyFrame.*` settings keys: when a camera that tracks well still takes a
//! keyframe. ORB-SLAM ignores them, so a settings file with them still runs there.
//!
//! ORB-SLAM takes a keyframe only when the frame tracks fewer than 75% of its reference
//! keyframe's points (40% while the map has one keyframe) or too few close points. A camera that sweeps slowly through a
//! well-mapped room keeps tracking well, so it can go hundreds of frames on one keyframe: the
//! map gets no new points and local bundle adjustment nothing new to correct, and the slow
//! drift that follows dominates the error (docs/BENCHMARKS.md, "a keyframe when the camera
//! has moved"). The moved-camera rule adds a keyframe once `MovedAfterFrames` frames have
//! passed since the last one *and* the camera has turned or travelled far enough from its
//! reference keyframe; a still camera never meets it, so it takes exactly ORB-SLAM's keyframes.
//!
//! ORB-SLAM's RGB-D keyframes make map points only for close keypoints (nearer than
//! `ThDepth`, or the 100 nearest), though the map's first keyframe makes them at every depth;
//! far structure seen later enters the map by triangulation between keyframes a baseline
//! apart. A camera that turns on the spot (a robot turning in place, a pan) never gets that
//! baseline, so the far background it turns towards, or that a walker hid from the first
//! keyframe, never enters the map. With `FarPointsOnTurn` a keyframe that has turned from its
//! reference keyframe but not travelled a baseline from any keyframe it sees makes points at
//! every depth its sensor gives; they enter pose optimisation and bundle adjustment as
//! ORB-SLAM's far points do, by their pixel alone. Keyframes of a travelling or still camera
//! keep ORB-SLAM's rule.

use super::reader::Reader;
use super::yaml_float;
use crate::Result;
use std::fmt::Write as _;

/// gyslam's `KeyFrame.*` keys: the moved-camera keyframe rule and far points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KeyFrameSettings {
    /// Frames since the last keyframe after which a camera that has moved takes one even while
    /// it tracks well (`KeyFrame.MovedAfterFrames`); 0 turns the rule off, leaving ORB-SLAM's
    /// rule alone.
    pub moved_after_frames: u32,
    /// Rotation from the reference keyframe, in degrees, that counts as moved
    /// (`KeyFrame.MovedRotationDeg`).
    pub moved_rotation_deg: f64,
    /// Distance from the reference keyframe, in metres, that counts as moved
    /// (`KeyFrame.MovedTranslation`).
    pub moved_translation: f64,
    /// Whether a keyframe taken after the camera turned on the spot also makes map points for
    /// its unmatched keypoints beyond `ThDepth` (`KeyFrame.FarPointsOnTurn`, 1 or 0), as the
    /// map's first keyframe does; 0 gives ORB-SLAM's rule (close keypoints, and the 100
    /// nearest when fewer are close) for every keyframe.
    pub far_points_on_turn: bool,
}

impl Default for KeyFrameSettings {
    /// A second of frames at 30 fps (ORB-SLAM's own longest gap while tracking is weak), and a
    /// turn of 2 degrees or 2 cm: about 20 pixels of image motion at TUM's focal length, past
    /// what one frame's matching window covers, far below what a still camera's pose noise
    /// reaches (it never triggers on the simulator's still cameras).
    fn default() -> Self {
        KeyFrameSettings {
            moved_after_frames: 30,
            moved_rotation_deg: 2.0,
            moved_translation: 0.02,
            far_points_on_turn: true,
        }
    }
}

impl KeyFrameSettings {
    /// Whether the moved-camera rule is on.
    pub fn moved_rule_on(&self) -> bool {
        self.moved_after_frames > 0
    }

    /// The `KeyFrame.*` keys, with a comment, for an ORB-SLAM3-layout settings file.
    pub(super) fn write_yaml(&self, out: &mut String) {
        let _ = write!(
            out,
            "\n# gyslam: a camera that tracks well still takes a keyframe this many frames after the last one\n# once it has turned or travelled this far from its reference keyframe (0 frames: ORB-SLAM's rule alone)\nKeyFrame.MovedAfterFrames: {}\nKeyFrame.MovedRotationDeg: {}\nKeyFrame.MovedTranslation: {}\n# gyslam: a keyframe that turned on the spot also makes map points beyond ThDepth (0: ORB-SLAM's close points only)\nKeyFrame.FarPointsOnTurn: {}\n",
            self.moved_after_frames,
            yaml_float(self.moved_rotation_deg),
            yaml_float(self.moved_translation),
            u8::from(self.far_points_on_turn)
        );
    }
}

impl Reader<'_> {
    /// The `KeyFrame.*` keys, each checked, defaults where absent: `MovedAfterFrames` (a
    /// non-negative integer), `MovedRotationDeg` and `MovedTranslation` (positive).
    pub(super) fn keyframes(&self) -> Result<KeyFrameSettings> {
        let defaults = KeyFrameSettings::default();
        let moved_after_frames = self
            .u32("KeyFrame.MovedAfterFrames")?
            .unwrap_or(defaults.moved_after_frames);
        let rotation_key = "KeyFrame.MovedRotationDeg";
        let moved_rotation_deg = match self.f64(rotation_key)? {
            None => defaults.moved_rotation_deg,
            Some(v) => self.positive(rotation_key, v)?,
        };
        let translation_key = "KeyFrame.MovedTranslation";
        let moved_translation = match self.f64(translation_key)? {
            None => defaults.moved_translation,
            Some(v) => self.positive(translation_key, v)?,
        };
        let far_points_key = "KeyFrame.FarPointsOnTurn";
        let far_points_on_turn = match self.u32(far_points_key)? {
            None => defaults.far_points_on_turn,
            Some(v) => self.flag(far_points_key, v)?,
        };
        Ok(KeyFrameSettings {
            moved_after_frames,
            moved_rotation_deg,
            moved_translation,
            far_points_on_turn,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{parse, ORBSLAM3_TUM3};
    use super::*;

    #[test]
    fn keyframe_keys_are_read_written_and_checked() {
        assert_eq!(parse(ORBSLAM3_TUM3).unwrap().keyframes, KeyFrameSettings::default());
        let text = format!(
            "{ORBSLAM3_TUM3}KeyFrame.MovedAfterFrames: 15\nKeyFrame.MovedRotationDeg: 5\nKeyFrame.MovedTranslation: 0.1\nKeyFrame.FarPointsOnTurn: 0\n"
        );
        let s = parse(&text).unwrap();
        assert_eq!(
            s.keyframes,
            KeyFrameSettings {
                moved_after_frames: 15,
                moved_rotation_deg: 5.0,
                moved_translation: 0.1,
                far_points_on_turn: false,
            }
        );
        assert!(s.keyframes.moved_rule_on());
        assert_eq!(parse(&s.to_orbslam3_yaml()).unwrap().keyframes, s.keyframes);
        let off = parse(&format!("{ORBSLAM3_TUM3}KeyFrame.MovedAfterFrames: 0\n")).unwrap();
        assert!(!off.keyframes.moved_rule_on());
        for (key, bad) in [
            ("KeyFrame.MovedAfterFrames", "-3"),
            ("KeyFrame.MovedAfterFrames", "2.5"),
            ("KeyFrame.MovedRotationDeg", "0"),
            ("KeyFrame.MovedTranslation", "-0.02"),
            ("KeyFrame.MovedTranslation", "far"),
            ("KeyFrame.FarPointsOnTurn", "2"),
            ("KeyFrame.FarPointsOnTurn", "-1"),
            ("KeyFrame.FarPointsOnTurn", "yes"),
        ] {
            let e = parse(&format!("{ORBSLAM3_TUM3}{key}: {bad}\n"))
                .unwrap_err()
                .to_string();
            assert!(e.contains(key), "{key}: {bad}: {e}");
        }
    }
}
