//! ORB-SLAM settings files for RGB-D cameras, in both layouts found in the wild:
//!
//! - ORB-SLAM2 (and ORB-SLAM3 before v1.0): `Camera.fx .. Camera.k3`, `Camera.bf`, `ThDepth`,
//!   `DepthMapFactor`;
//! - ORB-SLAM3 v1.0 (`File.version: "1.0"`): `Camera1.fx .. Camera1.k3`, `Camera.width/height/fps/RGB`,
//!   `Stereo.b`, `Stereo.ThDepth`, `RGBD.DepthMapFactor`;
//!
//! both with `ORBextractor.nFeatures/scaleFactor/nLevels/iniThFAST/minThFAST`, and gyslam's own
//! optional `Detector.DynamicClasses` (e.g. `[0, 1]`), `Detector.ConfThreshold`, `Detector.TimeoutMs`, `Detector.Precision` (auto, fp32 or bf16), `Detector.Workers` and `Detector.ImageSize`, and `KeyFrame.MovedAfterFrames`,
//! `KeyFrame.MovedRotationDeg`, `KeyFrame.MovedTranslation` and `KeyFrame.FarPointsOnTurn`. Unknown keys
//! are ignored (viewer settings, IMU, ...). Missing required keys are named in the error.

mod detector;
mod keyframes;
mod reader;

pub use detector::{DetectorPrecision, DetectorSettings, MAX_DETECTOR_IMGSZ};
pub use keyframes::KeyFrameSettings;

use crate::opencv_yaml::YamlDoc;
use crate::text::read_text;
use crate::{IoError, Result};
use gy_geom::{Distortion, PinholeCamera};
use reader::Reader;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SettingsFormat {
    /// `Camera.fx`, `Camera.bf`, `ThDepth`, `DepthMapFactor`.
    OrbSlam2,
    /// `File.version: "1.0"`, `Camera1.fx`, `Stereo.b`, `Stereo.ThDepth`, `RGBD.DepthMapFactor`.
    OrbSlam3,
}

/// ORB extractor parameters (ORB-SLAM's `ORBextractor.*`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbExtractorSettings {
    pub n_features: u32,
    pub scale_factor: f64,
    pub n_levels: u32,
    pub ini_th_fast: u32,
    pub min_th_fast: u32,
}

impl Default for OrbExtractorSettings {
    /// The values every ORB-SLAM TUM settings file ships.
    fn default() -> Self {
        OrbExtractorSettings {
            n_features: 1000,
            scale_factor: 1.2,
            n_levels: 8,
            ini_th_fast: 20,
            min_th_fast: 7,
        }
    }
}

/// Camera and front-end settings of an RGB-D sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    pub format: SettingsFormat,
    pub camera: PinholeCamera,
    pub fps: f64,
    /// Colour order of the input images: `true` = RGB (`Camera.RGB: 1`), `false` = BGR.
    pub rgb: bool,
    /// IR projector baseline times fx, in pixel-metres (`Camera.bf`, or `Stereo.b * fx`).
    pub bf: f64,
    /// Close/far threshold in baselines (`ThDepth` / `Stereo.ThDepth`).
    pub th_depth: f64,
    /// Raw depth units per metre (`DepthMapFactor` / `RGBD.DepthMapFactor`).
    pub depth_map_factor: f64,
    /// Keypoints whose depth reads farther than this (metres) are treated as having none
    /// (gyslam's `RGBD.MaxFeatureDepth`; 0, the default, is no limit, as ORB-SLAM3). A Kinect's
    /// depth past ~6 m comes in 15-25 cm steps (docs/BENCHMARKS.md).
    pub max_feature_depth: f64,
    /// Keypoints whose 5 x 5 depth neighbourhood spreads by more than this share of their own
    /// depth, and whose extremes' disparities a wrong reading would pass the stereo residual
    /// with, are treated as having none (gyslam's `RGBD.DepthEdgeRatio`; 0 is no check, as
    /// ORB-SLAM3; [`DEFAULT_DEPTH_EDGE_RATIO`] where absent): on a silhouette the reading may
    /// be the other surface's.
    pub depth_edge_ratio: f64,
    /// With `depth_edge_ratio` on: above this camera speed (m/s) every keypoint on a depth edge
    /// has none, near ones too (gyslam's `RGBD.DepthEdgeTravelSpeed`; 0 is never;
    /// [`DEFAULT_DEPTH_EDGE_TRAVEL_SPEED`] where absent): a silhouette's corner slides as the
    /// camera translates.
    pub depth_edge_travel_speed: f64,
    pub orb: OrbExtractorSettings,
    pub detector: DetectorSettings,
    /// When a camera that tracks well still takes a keyframe (gyslam's `KeyFrame.*` keys).
    pub keyframes: KeyFrameSettings,
}

impl Settings {
    /// Load a settings file.
    pub fn load(path: impl AsRef<Path>) -> Result<Settings> {
        let path = path.as_ref();
        Self::parse(&read_text(path)?, path)
    }

    /// Parse settings text; `path` names the source in error messages.
    pub fn parse(text: &str, path: &Path) -> Result<Settings> {
        let r = Reader {
            doc: YamlDoc::parse(text, path)?,
            path,
        };
        let v1 = r.scalar("File.version")?.is_some_and(|(v, _)| v == "1.0")
            || r.doc.entries.iter().any(|e| e.key.starts_with("Camera1."));
        let format = if v1 {
            SettingsFormat::OrbSlam3
        } else {
            SettingsFormat::OrbSlam2
        };
        if let Some((kind, line)) = r.scalar("Camera.type")? {
            if kind != "PinHole" {
                return Err(IoError::parse(
                    path,
                    line,
                    format!("`Camera.type: {kind}` is not supported; RGB-D needs a \"PinHole\" camera"),
                ));
            }
        }
        let cam = if v1 { "Camera1" } else { "Camera" };
        let key = |k: &str| format!("{cam}.{k}");
        let fx = r.positive(&key("fx"), r.required_f64(&key("fx"))?)?;
        let fy = r.positive(&key("fy"), r.required_f64(&key("fy"))?)?;
        let distortion = Distortion {
            k1: r.f64(&key("k1"))?.unwrap_or(0.0),
            k2: r.f64(&key("k2"))?.unwrap_or(0.0),
            p1: r.f64(&key("p1"))?.unwrap_or(0.0),
            p2: r.f64(&key("p2"))?.unwrap_or(0.0),
            k3: r.f64(&key("k3"))?.unwrap_or(0.0),
        };
        let width = r.at_least_one("Camera.width", r.required_u32("Camera.width")?)?;
        let height = r.at_least_one("Camera.height", r.required_u32("Camera.height")?)?;
        // A principal point outside the image is no calibration (a unit or key mix-up): with
        // it every map point projects off the image and tracking is lost without a word.
        let cx = r.inside(&key("cx"), r.required_f64(&key("cx"))?, width)?;
        let cy = r.inside(&key("cy"), r.required_f64(&key("cy"))?, height)?;
        let camera = PinholeCamera {
            fx,
            fy,
            cx,
            cy,
            width,
            height,
            distortion,
        };
        let (bf, th_depth, depth_map_factor) = if v1 {
            let b = r.positive("Stereo.b", r.required_f64("Stereo.b")?)?;
            (
                b * fx,
                r.required_f64("Stereo.ThDepth")?,
                r.required_f64("RGBD.DepthMapFactor")?,
            )
        } else {
            (
                r.positive("Camera.bf", r.required_f64("Camera.bf")?)?,
                r.required_f64("ThDepth")?,
                r.required_f64("DepthMapFactor")?,
            )
        };
        let depth_key = if v1 { "RGBD.DepthMapFactor" } else { "DepthMapFactor" };
        let depth_map_factor = r.positive(depth_key, depth_map_factor)?;
        let th_depth = r.positive(if v1 { "Stereo.ThDepth" } else { "ThDepth" }, th_depth)?;
        let max_feature_depth = r.zero_or_more("RGBD.MaxFeatureDepth", 0.0, "a depth in metres")?;
        let depth_edge_ratio = r.zero_or_more(
            "RGBD.DepthEdgeRatio",
            DEFAULT_DEPTH_EDGE_RATIO,
            "a share of the depth such as 0.1",
        )?;
        let depth_edge_travel_speed = r.zero_or_more(
            "RGBD.DepthEdgeTravelSpeed",
            DEFAULT_DEPTH_EDGE_TRAVEL_SPEED,
            "a camera speed in m/s",
        )?;
        let defaults = OrbExtractorSettings::default();
        let orb = OrbExtractorSettings {
            n_features: r.u32("ORBextractor.nFeatures")?.unwrap_or(defaults.n_features),
            scale_factor: r.f64("ORBextractor.scaleFactor")?.unwrap_or(defaults.scale_factor),
            n_levels: r.u32("ORBextractor.nLevels")?.unwrap_or(defaults.n_levels),
            ini_th_fast: r.u32("ORBextractor.iniThFAST")?.unwrap_or(defaults.ini_th_fast),
            min_th_fast: r.u32("ORBextractor.minThFAST")?.unwrap_or(defaults.min_th_fast),
        };
        if orb.scale_factor <= 1.0 {
            let key = "ORBextractor.scaleFactor";
            return Err(r.bad_value(key, format!("`{key}` must be greater than 1")));
        }
        r.at_least_one("ORBextractor.nFeatures", orb.n_features)?;
        r.at_least_one("ORBextractor.nLevels", orb.n_levels)?;
        let fps = match r.f64("Camera.fps")? {
            Some(f) if f > 0.0 => f,
            _ => 30.0, // ORB-SLAM2's own fallback for a missing or zero fps.
        };
        let rgb = r.f64("Camera.RGB")? != Some(0.0);
        let detector = r.detector()?;
        let keyframes = r.keyframes()?;
        Ok(Settings {
            format,
            camera,
            fps,
            rgb,
            bf,
            th_depth,
            depth_map_factor,
            max_feature_depth,
            depth_edge_ratio,
            depth_edge_travel_speed,
            orb,
            detector,
            keyframes,
        })
    }

    /// IR projector baseline in metres.
    pub fn baseline(&self) -> f64 {
        self.bf / self.camera.fx
    }

    /// Depth (metres) below which a point is "close" — ORB-SLAM's `mThDepth = bf * ThDepth / fx`.
    pub fn close_depth_threshold(&self) -> f64 {
        self.bf * self.th_depth / self.camera.fx
    }

    /// Names of the built-in presets.
    pub const PRESETS: [&'static str; 3] = ["TUM1", "TUM2", "TUM3"];

    /// The calibrations ORB-SLAM ships for the TUM RGB-D cameras (freiburg1/2/3), by name
    /// (`TUM1`, `TUM2`, `TUM3`, case-insensitive).
    pub fn preset(name: &str) -> Option<Settings> {
        let (fx, fy, cx, cy, d, bf, depth_map_factor) = match name.to_ascii_uppercase().as_str() {
            // ORB-SLAM3 v1.0 Examples/RGB-D/TUM1.yaml: Stereo.b 0.07732.
            "TUM1" => (
                517.306408,
                516.469215,
                318.643040,
                255.313989,
                Distortion {
                    k1: 0.262383,
                    k2: -0.953104,
                    p1: -0.005358,
                    p2: 0.002628,
                    k3: 1.163314,
                },
                0.07732 * 517.306408,
                5000.0,
            ),
            // Examples/RGB-D/TUM2.yaml: Camera.bf 40.0, DepthMapFactor 5208.0.
            "TUM2" => (
                520.908620,
                521.007327,
                325.141442,
                249.701764,
                Distortion {
                    k1: 0.231222,
                    k2: -0.784899,
                    p1: -0.003257,
                    p2: -0.000105,
                    k3: 0.917205,
                },
                40.0,
                5208.0,
            ),
            // ORB-SLAM3 v1.0 Examples/RGB-D/TUM3.yaml: Stereo.b 0.0747, no distortion.
            "TUM3" => (
                535.4,
                539.2,
                320.1,
                247.6,
                Distortion::default(),
                0.0747 * 535.4,
                5000.0,
            ),
            _ => return None,
        };
        Some(Settings {
            format: SettingsFormat::OrbSlam3,
            camera: PinholeCamera {
                fx,
                fy,
                cx,
                cy,
                width: 640,
                height: 480,
                distortion: d,
            },
            fps: 30.0,
            rgb: true,
            bf,
            th_depth: 40.0,
            depth_map_factor,
            max_feature_depth: 0.0,
            depth_edge_ratio: DEFAULT_DEPTH_EDGE_RATIO,
            depth_edge_travel_speed: DEFAULT_DEPTH_EDGE_TRAVEL_SPEED,
            orb: OrbExtractorSettings::default(),
            detector: DetectorSettings::default(),
            keyframes: KeyFrameSettings::default(),
        })
    }

    /// `path` if it names a file, else a preset of that name.
    pub fn load_or_preset(spec: &str) -> Result<Settings> {
        let path = PathBuf::from(spec);
        if path.is_file() {
            return Settings::load(&path);
        }
        Settings::preset(spec).ok_or_else(|| {
            IoError::invalid(
                &path,
                format!("no such settings file, nor a preset ({})", Settings::PRESETS.join(", ")),
            )
        })
    }

    /// The settings as an ORB-SLAM3 v1.0 file (`%YAML:1.0`), readable by ORB-SLAM3 and by us.
    pub fn to_orbslam3_yaml(&self) -> String {
        let c = &self.camera;
        let d = &c.distortion;
        let mut s = String::from("%YAML:1.0\n\nFile.version: \"1.0\"\n\nCamera.type: \"PinHole\"\n\n");
        for (k, v) in [
            ("fx", c.fx),
            ("fy", c.fy),
            ("cx", c.cx),
            ("cy", c.cy),
            ("k1", d.k1),
            ("k2", d.k2),
            ("p1", d.p1),
            ("p2", d.p2),
            ("k3", d.k3),
        ] {
            let _ = writeln!(s, "Camera1.{k}: {}", yaml_float(v));
        }
        let _ = write!(
            s,
            "\nCamera.width: {}\nCamera.height: {}\nCamera.fps: {}\nCamera.RGB: {}\n\nStereo.ThDepth: {}\nStereo.b: {}\n\nRGBD.DepthMapFactor: {}\n\n",
            c.width,
            c.height,
            yaml_float(self.fps),
            u8::from(self.rgb),
            yaml_float(self.th_depth),
            yaml_float(self.baseline()),
            yaml_float(self.depth_map_factor)
        );
        let o = &self.orb;
        let _ = write!(
            s,
            "ORBextractor.nFeatures: {}\nORBextractor.scaleFactor: {}\nORBextractor.nLevels: {}\nORBextractor.iniThFAST: {}\nORBextractor.minThFAST: {}\n",
            o.n_features,
            yaml_float(o.scale_factor),
            o.n_levels,
            o.ini_th_fast,
            o.min_th_fast
        );
        let _ = write!(
            s,
            "\n# gyslam: keypoints on a depth edge (5x5 readings spreading by more than this share of the depth) get no\n# depth where a wrong surface's reading would pass the stereo residual; every edge above this camera speed\n# (m/s); 0: no check, as ORB-SLAM3\nRGBD.DepthEdgeRatio: {}\nRGBD.DepthEdgeTravelSpeed: {}\n",
            yaml_float(self.depth_edge_ratio),
            yaml_float(self.depth_edge_travel_speed)
        );
        self.detector.write_yaml(&mut s);
        self.keyframes.write_yaml(&mut s);
        s
    }
}

/// `RGBD.DepthEdgeRatio` where a file has none: a keypoint whose 5x5 depth neighbourhood
/// spreads by more than 10% of its depth sits on a depth edge (docs/BENCHMARKS.md, "Far
/// silhouettes"). 0 in a file gives ORB-SLAM3's behaviour.
pub const DEFAULT_DEPTH_EDGE_RATIO: f64 = 0.1;
/// `RGBD.DepthEdgeTravelSpeed` where a file has none, m/s: above it (1 cm a frame at 30 FPS, a
/// transport robot's pace rather than a handheld camera's) every depth edge loses its depth.
pub const DEFAULT_DEPTH_EDGE_TRAVEL_SPEED: f64 = 0.3;

/// A float that OpenCV reads back as a float (always with a decimal point), at full precision.
fn yaml_float(v: f64) -> String {
    let s = format!("{v}");
    if s.contains('.') {
        s
    } else {
        format!("{s}.0")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(super) const ORBSLAM2_TUM1: &str = "%YAML:1.0\n\n# Camera Parameters. Adjust them!\nCamera.fx: 517.306408\nCamera.fy: 516.469215\nCamera.cx: 318.643040\nCamera.cy: 255.313989\n\nCamera.k1: 0.262383\nCamera.k2: -0.953104\nCamera.p1: -0.005358\nCamera.p2: 0.002628\nCamera.k3: 1.163314\n\nCamera.width: 640\nCamera.height: 480\n\n# Camera frames per second \nCamera.fps: 30.0\n\n# IR projector baseline times fx (aprox.)\nCamera.bf: 40.0\n\n# Color order of the images (0: BGR, 1: RGB. It is ignored if images are grayscale)\nCamera.RGB: 1\n\n# Close/Far threshold. Baseline times.\nThDepth: 40.0\n\n# Deptmap values factor \nDepthMapFactor: 5000.0\n\nORBextractor.nFeatures: 1000\nORBextractor.scaleFactor: 1.2\nORBextractor.nLevels: 8\nORBextractor.iniThFAST: 20\nORBextractor.minThFAST: 7\n\nViewer.KeyFrameSize: 0.05\nViewer.PointSize:2\n";

    pub(super) const ORBSLAM3_TUM3: &str = "%YAML:1.0\n\nFile.version: \"1.0\"\n\nCamera.type: \"PinHole\"\n\nCamera1.fx: 535.4\nCamera1.fy: 539.2\nCamera1.cx: 320.1\nCamera1.cy: 247.6\n\nCamera1.k1: 0.0\nCamera1.k2: 0.0\nCamera1.p1: 0.0\nCamera1.p2: 0.0\n\nCamera.width: 640\nCamera.height: 480\n\nCamera.fps: 30\nCamera.RGB: 1\n\nStereo.ThDepth: 40.0\nStereo.b: 0.0747\n\nRGBD.DepthMapFactor: 5000.0 # 1.0 for ROS_bag\n\nORBextractor.nFeatures: 1000\nORBextractor.scaleFactor: 1.2\nORBextractor.nLevels: 8\nORBextractor.iniThFAST: 20\nORBextractor.minThFAST: 7\n";

    pub(super) fn parse(text: &str) -> Result<Settings> {
        Settings::parse(text, Path::new("cam.yaml"))
    }

    #[test]
    fn gyslam_depth_keys_are_optional_and_checked() {
        let field = |s: &Settings, key: &str| match key {
            "RGBD.MaxFeatureDepth" => s.max_feature_depth,
            "RGBD.DepthEdgeRatio" => s.depth_edge_ratio,
            _ => s.depth_edge_travel_speed,
        };
        for (key, default, good) in [
            ("RGBD.MaxFeatureDepth", 0.0, 6.0),
            ("RGBD.DepthEdgeRatio", DEFAULT_DEPTH_EDGE_RATIO, 0.05),
            ("RGBD.DepthEdgeTravelSpeed", DEFAULT_DEPTH_EDGE_TRAVEL_SPEED, 0.5),
        ] {
            assert_eq!(
                field(&parse(ORBSLAM3_TUM3).unwrap(), key),
                default,
                "{key}: its default where absent"
            );
            let off = parse(&format!("{ORBSLAM3_TUM3}{key}: 0\n")).unwrap();
            assert_eq!(field(&off, key), 0.0, "{key}: 0 is off");
            let s = parse(&format!("{ORBSLAM3_TUM3}{key}: {good}\n")).unwrap();
            assert_eq!(field(&s, key), good);
            for bad in ["-0.1", "far"] {
                let e = parse(&format!("{ORBSLAM3_TUM3}{key}: {bad}\n"))
                    .unwrap_err()
                    .to_string();
                assert!(e.contains(key) && e.contains("cam.yaml"), "{key} {bad}: {e}");
            }
        }
    }

    #[test]
    fn reads_orbslam2_layout() {
        let s = parse(ORBSLAM2_TUM1).unwrap();
        assert_eq!(s.format, SettingsFormat::OrbSlam2);
        assert_eq!(s.camera.fx, 517.306408);
        assert_eq!(s.camera.distortion.k3, 1.163314);
        assert_eq!((s.bf, s.th_depth, s.depth_map_factor), (40.0, 40.0, 5000.0));
        assert_eq!(s.orb, OrbExtractorSettings::default());
        assert!((s.close_depth_threshold() - 40.0 * 40.0 / 517.306408).abs() < 1e-12);
    }

    #[test]
    fn reads_orbslam3_v1_layout() {
        let s = parse(ORBSLAM3_TUM3).unwrap();
        assert_eq!(s.format, SettingsFormat::OrbSlam3);
        assert_eq!(
            (s.camera.fx, s.camera.fy, s.camera.cx, s.camera.cy),
            (535.4, 539.2, 320.1, 247.6)
        );
        assert!((s.baseline() - 0.0747).abs() < 1e-15);
        assert_eq!(s.depth_map_factor, 5000.0);
        assert_eq!(s, Settings::preset("tum3").unwrap());
    }

    #[test]
    fn presets_round_trip_through_the_orbslam3_writer() {
        for name in Settings::PRESETS {
            let s = Settings::preset(name).unwrap();
            let back = parse(&s.to_orbslam3_yaml()).unwrap();
            assert_eq!(back.camera, s.camera, "{name}");
            assert!((back.bf - s.bf).abs() < 1e-12, "{name}");
            assert_eq!(back.depth_map_factor, s.depth_map_factor);
            assert_eq!(back.orb, s.orb);
            assert_eq!(
                (back.depth_edge_ratio, back.depth_edge_travel_speed),
                (s.depth_edge_ratio, s.depth_edge_travel_speed)
            );
        }
        assert_eq!(Settings::preset("TUM2").unwrap().depth_map_factor, 5208.0);
        assert!(Settings::preset("TUM4").is_none());
    }

    #[test]
    fn missing_and_bad_keys_are_named() {
        let no_fx = ORBSLAM3_TUM3.replace("Camera1.fx: 535.4\n", "");
        assert_eq!(
            parse(&no_fx).unwrap_err().to_string(),
            "cam.yaml: missing required key `Camera1.fx`"
        );
        let no_bf = ORBSLAM2_TUM1.replace("Camera.bf: 40.0\n", "");
        assert_eq!(
            parse(&no_bf).unwrap_err().to_string(),
            "cam.yaml: missing required key `Camera.bf`"
        );
        let bad = ORBSLAM2_TUM1.replace("Camera.cx: 318.643040", "Camera.cx: abc");
        assert_eq!(
            parse(&bad).unwrap_err().to_string(),
            "cam.yaml:6: `Camera.cx`: `abc` is not a finite number"
        );
        let fisheye = ORBSLAM3_TUM3.replace("\"PinHole\"", "\"KannalaBrandt8\"");
        assert!(parse(&fisheye)
            .unwrap_err()
            .to_string()
            .starts_with("cam.yaml:5: `Camera.type: KannalaBrandt8` is not supported"));
        let frac = ORBSLAM3_TUM3.replace("nLevels: 8", "nLevels: 8.5");
        assert!(parse(&frac)
            .unwrap_err()
            .to_string()
            .contains("`ORBextractor.nLevels` must be a non-negative integer"));
    }

    #[test]
    fn values_that_would_lose_tracking_silently_are_errors_naming_their_line() {
        // Each of these once parsed and then tracked nothing (nFeatures 0, the principal point
        // off the image) or bounded every projection by a zero-pixel image (width 0).
        for (from, to, needle) in [
            (
                "Camera.width: 640",
                "Camera.width: 0",
                ":17: `Camera.width` must be at least 1",
            ),
            (
                "Camera.height: 480",
                "Camera.height: 0",
                ":18: `Camera.height` must be at least 1",
            ),
            (
                "Camera1.cx: 320.1",
                "Camera1.cx: 1e30",
                ":9: `Camera1.cx` 1000000000000000000000000000000 lies outside the image (0 to 640 pixels)",
            ),
            (
                "Camera1.cy: 247.6",
                "Camera1.cy: -3",
                ":10: `Camera1.cy` -3 lies outside the image (0 to 480 pixels)",
            ),
            (
                "Stereo.ThDepth: 40.0",
                "Stereo.ThDepth: -1.0",
                ":23: `Stereo.ThDepth` must be positive, found -1",
            ),
            (
                "ORBextractor.nFeatures: 1000",
                "ORBextractor.nFeatures: 0",
                ":28: `ORBextractor.nFeatures` must be at least 1",
            ),
        ] {
            let text = ORBSLAM3_TUM3.replace(from, to);
            assert_ne!(text, ORBSLAM3_TUM3, "{from}");
            let e = parse(&text).unwrap_err().to_string();
            assert!(e.contains(needle), "{to}: {e}");
        }
        let v2 = ORBSLAM2_TUM1.replace("ThDepth: 40.0", "ThDepth: 0");
        assert!(parse(&v2)
            .unwrap_err()
            .to_string()
            .contains("`ThDepth` must be positive"));
    }

    #[test]
    fn orb_keys_default_when_absent() {
        let minimal = "%YAML:1.0\nCamera.fx: 500\nCamera.fy: 500\nCamera.cx: 320\nCamera.cy: 240\nCamera.width: 640\nCamera.height: 480\nCamera.bf: 40\nThDepth: 40\nDepthMapFactor: 1000\nORBextractor.nFeatures: 2000\n";
        let s = parse(minimal).unwrap();
        assert_eq!(s.orb.n_features, 2000);
        assert_eq!(s.orb.n_levels, 8);
        assert_eq!(s.fps, 30.0);
        assert!(s.rgb);
        assert_eq!(s.detector, DetectorSettings::default());
    }
}
