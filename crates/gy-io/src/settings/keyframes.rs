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

use super::reader::Reader;
use super::yaml_float;
use crate::Result;
use std::fmt::Write as _;

/// The moved-camera keyframe rule (gyslam's `KeyFrame.*` keys).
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
            "\n# gyslam: a camera that tracks well still takes a keyframe this many frames after the last one\n# once it has turned or travelled this far from its reference keyframe (0 frames: ORB-SLAM's rule alone)\nKeyFrame.MovedAfterFrames: {}\nKeyFrame.MovedRotationDeg: {}\nKeyFrame.MovedTranslation: {}\n",
            self.moved_after_frames,
            yaml_float(self.moved_rotation_deg),
            yaml_float(self.moved_translation)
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
        Ok(KeyFrameSettings {
            moved_after_frames,
            moved_rotation_deg,
            moved_translation,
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
            "{ORBSLAM3_TUM3}KeyFrame.MovedAfterFrames: 15\nKeyFrame.MovedRotationDeg: 5\nKeyFrame.MovedTranslation: 0.1\n"
        );
        let s = parse(&text).unwrap();
        assert_eq!(
            s.keyframes,
            KeyFrameSettings {
                moved_after_frames: 15,
                moved_rotation_deg: 5.0,
                moved_translation: 0.1,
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
        ] {
            let e = parse(&format!("{ORBSLAM3_TUM3}{key}: {bad}\n"))
                .unwrap_err()
                .to_string();
            assert!(e.contains(key), "{key}: {bad}: {e}");
        }
    }
}
