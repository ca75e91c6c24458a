//! ORB-SLAM settings files for RGB-D cameras, in both layouts found in the wild:
//!
//! - ORB-SLAM2 (and ORB-SLAM3 before v1.0): `Camera.fx .. Camera.k3`, `Camera.bf`, `ThDepth`,
//!   `DepthMapFactor`;
//! - ORB-SLAM3 v1.0 (`File.version: "1.0"`): `Camera1.fx .. Camera1.k3`, `Camera.width/height/fps/RGB`,
//!   `Stereo.b`, `Stereo.ThDepth`, `RGBD.DepthMapFactor`;
//!
//! both with `ORBextractor.nFeatures/scaleFactor/nLevels/iniThFAST/minThFAST`, and gyslam's own
//! optional `Detector.DynamicClasses` (e.g. `[0, 1]`), `Detector.ConfThreshold`, `Detector.TimeoutMs`, `Detector.Precision` (auto, fp32 or bf16), `Detector.Workers` and `Detector.ImageSize`. Unknown keys
//! are ignored (viewer settings, IMU, ...). Missing required keys are named in the error.

use crate::opencv_yaml::{YamlDoc, YamlValue};
use crate::text::read_text;
use crate::{IoError, Result};
use gy_geom::{Distortion, PinholeCamera};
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

/// Which detections count as dynamic objects (gyslam's `Detector.*` keys).
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorSettings {
    /// Class ids whose boxes are dynamic (`Detector.DynamicClasses`).
    pub dynamic_classes: Vec<usize>,
    /// Boxes below this confidence are ignored (`Detector.ConfThreshold`).
    pub conf_threshold: f64,
    /// A frame whose detection takes longer is tracked without boxes (`Detector.TimeoutMs`;
    /// not applied in `--sequential` runs, which wait, to stay reproducible).
    pub timeout_ms: f64,
    /// The arithmetic of the network's convolution products (`Detector.Precision`).
    pub precision: DetectorPrecision,
    /// Frames detected at once, each on its own thread (`Detector.Workers`, at least 1): frame
    /// `i` goes to worker `i mod workers`. Two keep both cores of a 2-core CPU busy where one
    /// detection takes longer than the rest of a frame's work; each frame waits longer (its
    /// latency grows), but more frames are done per second.
    pub workers: usize,
    /// The network's input size in pixels, the longer side (`Detector.ImageSize`, a multiple of
    /// 32); `None`: the size the weights were trained at (their metadata). Larger finds smaller
    /// and more truncated objects and costs time with the square of the size.
    pub imgsz: Option<usize>,
}

/// The largest `Detector.ImageSize`: YOLOv5's largest pretrained size (P6 models), well past
/// real time on a CPU.
pub const MAX_DETECTOR_IMGSZ: u32 = 1280;

/// `Detector.Precision`: the detector network's arithmetic in the SLAM pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DetectorPrecision {
    /// bf16 where the CPU has AMX tiles, else fp32 (the default: on the shipped model bf16
    /// scores the same mAP and takes half the time, docs/BENCHMARKS.md).
    Auto,
    /// Exact single precision everywhere.
    Fp32,
    /// bf16 on AMX tiles; fp32 with a warning on CPUs without them.
    Bf16,
}

impl DetectorPrecision {
    pub fn name(self) -> &'static str {
        match self {
            DetectorPrecision::Auto => "auto",
            DetectorPrecision::Fp32 => "fp32",
            DetectorPrecision::Bf16 => "bf16",
        }
    }
}

impl Default for DetectorSettings {
    /// Person (0) and robot (1), the simulator's and GY-SLAM's ids; package (2) is static
    /// unless carried, and a carried package lies inside its carrier's box. YOLOv5's
    /// detect.py confidence default.
    fn default() -> Self {
        DetectorSettings {
            dynamic_classes: vec![0, 1],
            conf_threshold: 0.25,
            timeout_ms: 250.0,
            precision: DetectorPrecision::Auto,
            workers: 2,
            imgsz: None,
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
    pub orb: OrbExtractorSettings,
    pub detector: DetectorSettings,
}

struct Reader<'a> {
    doc: YamlDoc,
    path: &'a Path,
}

impl Reader<'_> {
    fn scalar(&self, key: &str) -> Result<Option<(String, usize)>> {
        match self.doc.get(key) {
            None => Ok(None),
            Some(e) => match &e.value {
                YamlValue::Scalar { text, .. } => Ok(Some((text.clone(), e.line))),
                _ => Err(IoError::parse(
                    self.path,
                    e.line,
                    format!("`{key}` must be a single value"),
                )),
            },
        }
    }

    fn f64(&self, key: &str) -> Result<Option<f64>> {
        let Some((text, line)) = self.scalar(key)? else {
            return Ok(None);
        };
        match text.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(Some(v)),
            _ => Err(IoError::parse(
                self.path,
                line,
                format!("`{key}`: `{text}` is not a finite number"),
            )),
        }
    }

    /// `Detector.DynamicClasses` (a sequence of class ids, or one id) and
    /// `Detector.ConfThreshold` (in [0, 1]), defaults where absent.
    fn detector(&self) -> Result<DetectorSettings> {
        let defaults = DetectorSettings::default();
        let key = "Detector.DynamicClasses";
        let dynamic_classes = match self.doc.get(key) {
            None => defaults.dynamic_classes,
            Some(e) => {
                let items: Vec<String> = match &e.value {
                    YamlValue::Sequence(items) => items.clone(),
                    YamlValue::Scalar { text, .. } => vec![text.clone()],
                    _ => {
                        return Err(IoError::parse(
                            self.path,
                            e.line,
                            format!("`{key}` must be a list of class ids"),
                        ))
                    }
                };
                items
                    .iter()
                    .map(|t| {
                        t.trim()
                            .parse::<usize>()
                            .map_err(|_| IoError::parse(self.path, e.line, format!("`{key}`: `{t}` is not a class id")))
                    })
                    .collect::<Result<Vec<usize>>>()?
            }
        };
        let conf_key = "Detector.ConfThreshold";
        let conf_threshold = match self.f64(conf_key)? {
            None => defaults.conf_threshold,
            Some(c) if (0.0..=1.0).contains(&c) => c,
            Some(c) => {
                let line = self.doc.get(conf_key).map_or(0, |e| e.line);
                return Err(IoError::parse(
                    self.path,
                    line,
                    format!("`{conf_key}` must be in [0, 1], found {c}"),
                ));
            }
        };
        let timeout_key = "Detector.TimeoutMs";
        let timeout_ms = match self.f64(timeout_key)? {
            None => defaults.timeout_ms,
            Some(t) if t > 0.0 => t,
            Some(t) => {
                let line = self.doc.get(timeout_key).map_or(0, |e| e.line);
                return Err(IoError::parse(
                    self.path,
                    line,
                    format!("`{timeout_key}` must be a positive number of milliseconds, found {t}"),
                ));
            }
        };
        let precision_key = "Detector.Precision";
        let precision = match self.scalar(precision_key)? {
            None => defaults.precision,
            Some((v, line)) => match v.trim_matches(|c| c == '"' || c == '\'').to_ascii_lowercase().as_str() {
                "auto" => DetectorPrecision::Auto,
                "fp32" => DetectorPrecision::Fp32,
                "bf16" => DetectorPrecision::Bf16,
                other => {
                    return Err(IoError::parse(
                        self.path,
                        line,
                        format!("`{precision_key}` must be auto, fp32 or bf16, found `{other}`"),
                    ))
                }
            },
        };
        let workers_key = "Detector.Workers";
        let workers = match self.u32(workers_key)? {
            None => defaults.workers,
            Some(0) => {
                let line = self.doc.get(workers_key).map_or(0, |e| e.line);
                return Err(IoError::parse(
                    self.path,
                    line,
                    format!("`{workers_key}` must be at least 1"),
                ));
            }
            Some(w) => w as usize,
        };
        let imgsz_key = "Detector.ImageSize";
        let imgsz = match self.u32(imgsz_key)? {
            None => None,
            Some(n) if n % 32 == 0 && (32..=MAX_DETECTOR_IMGSZ).contains(&n) => Some(n as usize),
            Some(n) => {
                let line = self.doc.get(imgsz_key).map_or(0, |e| e.line);
                return Err(IoError::parse(
                    self.path,
                    line,
                    format!("`{imgsz_key}` must be a multiple of 32 (the network's stride) from 32 to {MAX_DETECTOR_IMGSZ}, found {n}"),
                ));
            }
        };
        Ok(DetectorSettings {
            dynamic_classes,
            conf_threshold,
            timeout_ms,
            precision,
            workers,
            imgsz,
        })
    }

    fn required_f64(&self, key: &str) -> Result<f64> {
        self.f64(key)?.ok_or_else(|| IoError::MissingKey {
            path: self.path.to_path_buf(),
            key: key.to_string(),
        })
    }

    /// A non-negative integer; `1000.0` is accepted as OpenCV would read it.
    fn u32(&self, key: &str) -> Result<Option<u32>> {
        let Some(v) = self.f64(key)? else {
            return Ok(None);
        };
        if v < 0.0 || v.fract() != 0.0 || v > u32::MAX as f64 {
            let line = self.doc.get(key).map_or(0, |e| e.line);
            return Err(IoError::parse(
                self.path,
                line,
                format!("`{key}` must be a non-negative integer, found {v}"),
            ));
        }
        Ok(Some(v as u32))
    }

    fn required_u32(&self, key: &str) -> Result<u32> {
        self.u32(key)?.ok_or_else(|| IoError::MissingKey {
            path: self.path.to_path_buf(),
            key: key.to_string(),
        })
    }

    /// A parse error at `key`'s line.
    fn bad_value(&self, key: &str, message: String) -> IoError {
        let line = self.doc.get(key).map_or(0, |e| e.line);
        IoError::parse(self.path, line, message)
    }

    fn at_least_one(&self, key: &str, value: u32) -> Result<u32> {
        if value >= 1 {
            return Ok(value);
        }
        Err(self.bad_value(key, format!("`{key}` must be at least 1")))
    }

    /// A principal-point coordinate, which must lie in the image: `0 <= value <= size`.
    fn inside(&self, key: &str, value: f64, size: u32) -> Result<f64> {
        if (0.0..=size as f64).contains(&value) {
            return Ok(value);
        }
        Err(self.bad_value(
            key,
            format!("`{key}` {value} lies outside the image (0 to {size} pixels)"),
        ))
    }

    fn positive(&self, key: &str, value: f64) -> Result<f64> {
        if value > 0.0 {
            return Ok(value);
        }
        Err(self.bad_value(key, format!("`{key}` must be positive, found {value}")))
    }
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
        Ok(Settings {
            format,
            camera,
            fps,
            rgb,
            bf,
            th_depth,
            depth_map_factor,
            orb,
            detector,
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
            orb: OrbExtractorSettings::default(),
            detector: DetectorSettings::default(),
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
        let classes: Vec<String> = self.detector.dynamic_classes.iter().map(|c| c.to_string()).collect();
        let _ = write!(
            s,
            "\n# gyslam: class ids treated as dynamic, the detections' confidence threshold, and how long a\n# frame's detection may take before the frame is tracked without boxes; the network's arithmetic\n# (auto: bf16 on AMX tiles where the CPU has them, else fp32); frames detected at once, a thread each\nDetector.DynamicClasses: [{}]\nDetector.ConfThreshold: {}\nDetector.TimeoutMs: {}\nDetector.Precision: {}\nDetector.Workers: {}\n",
            classes.join(", "),
            yaml_float(self.detector.conf_threshold),
            yaml_float(self.detector.timeout_ms),
            self.detector.precision.name(),
            self.detector.workers
        );
        if let Some(n) = self.detector.imgsz {
            let _ = writeln!(
                s,
                "# the network's input size (default: the size its weights were trained at)\nDetector.ImageSize: {n}"
            );
        }
        s
    }
}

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

    const ORBSLAM2_TUM1: &str = "%YAML:1.0\n\n# Camera Parameters. Adjust them!\nCamera.fx: 517.306408\nCamera.fy: 516.469215\nCamera.cx: 318.643040\nCamera.cy: 255.313989\n\nCamera.k1: 0.262383\nCamera.k2: -0.953104\nCamera.p1: -0.005358\nCamera.p2: 0.002628\nCamera.k3: 1.163314\n\nCamera.width: 640\nCamera.height: 480\n\n# Camera frames per second \nCamera.fps: 30.0\n\n# IR projector baseline times fx (aprox.)\nCamera.bf: 40.0\n\n# Color order of the images (0: BGR, 1: RGB. It is ignored if images are grayscale)\nCamera.RGB: 1\n\n# Close/Far threshold. Baseline times.\nThDepth: 40.0\n\n# Deptmap values factor \nDepthMapFactor: 5000.0\n\nORBextractor.nFeatures: 1000\nORBextractor.scaleFactor: 1.2\nORBextractor.nLevels: 8\nORBextractor.iniThFAST: 20\nORBextractor.minThFAST: 7\n\nViewer.KeyFrameSize: 0.05\nViewer.PointSize:2\n";

    const ORBSLAM3_TUM3: &str = "%YAML:1.0\n\nFile.version: \"1.0\"\n\nCamera.type: \"PinHole\"\n\nCamera1.fx: 535.4\nCamera1.fy: 539.2\nCamera1.cx: 320.1\nCamera1.cy: 247.6\n\nCamera1.k1: 0.0\nCamera1.k2: 0.0\nCamera1.p1: 0.0\nCamera1.p2: 0.0\n\nCamera.width: 640\nCamera.height: 480\n\nCamera.fps: 30\nCamera.RGB: 1\n\nStereo.ThDepth: 40.0\nStereo.b: 0.0747\n\nRGBD.DepthMapFactor: 5000.0 # 1.0 for ROS_bag\n\nORBextractor.nFeatures: 1000\nORBextractor.scaleFactor: 1.2\nORBextractor.nLevels: 8\nORBextractor.iniThFAST: 20\nORBextractor.minThFAST: 7\n";

    fn parse(text: &str) -> Result<Settings> {
        Settings::parse(text, Path::new("cam.yaml"))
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

    #[test]
    fn detector_keys_are_read_written_and_checked() {
        let text = format!("{ORBSLAM3_TUM3}Detector.DynamicClasses: [0, 1, 2]\nDetector.ConfThreshold: 0.4\n");
        let s = parse(&text).unwrap();
        assert_eq!(s.detector.dynamic_classes, vec![0, 1, 2]);
        assert_eq!(s.detector.conf_threshold, 0.4);
        assert_eq!(parse(&s.to_orbslam3_yaml()).unwrap().detector, s.detector);
        let one = format!("{ORBSLAM3_TUM3}Detector.DynamicClasses: 0\n");
        assert_eq!(parse(&one).unwrap().detector.dynamic_classes, vec![0]);
        let bad = format!("{ORBSLAM3_TUM3}Detector.DynamicClasses: [0, person]\n");
        assert!(parse(&bad)
            .unwrap_err()
            .to_string()
            .contains("`person` is not a class id"));
        let t = format!("{ORBSLAM3_TUM3}Detector.TimeoutMs: 40\n");
        assert_eq!(parse(&t).unwrap().detector.timeout_ms, 40.0);
        let t = format!("{ORBSLAM3_TUM3}Detector.TimeoutMs: 0\n");
        assert!(parse(&t).unwrap_err().to_string().contains("TimeoutMs"));
        let conf = format!("{ORBSLAM3_TUM3}Detector.ConfThreshold: 1.5\n");
        assert!(parse(&conf).unwrap_err().to_string().contains("must be in [0, 1]"));
        assert_eq!(
            parse(ORBSLAM3_TUM3).unwrap().detector.precision,
            DetectorPrecision::Auto
        );
        for (name, want) in [
            ("bf16", DetectorPrecision::Bf16),
            ("fp32", DetectorPrecision::Fp32),
            ("auto", DetectorPrecision::Auto),
        ] {
            let p = format!("{ORBSLAM3_TUM3}Detector.Precision: {name}\n");
            let parsed = parse(&p).unwrap();
            assert_eq!(parsed.detector.precision, want);
            assert_eq!(parse(&parsed.to_orbslam3_yaml()).unwrap().detector, parsed.detector);
        }
        let p = format!("{ORBSLAM3_TUM3}Detector.Precision: int4\n");
        let e = parse(&p).unwrap_err().to_string();
        assert!(e.contains("auto, fp32 or bf16") && e.contains("int4"), "{e}");
        assert_eq!(parse(ORBSLAM3_TUM3).unwrap().detector.workers, 2);
        let w = parse(&format!("{ORBSLAM3_TUM3}Detector.Workers: 3\n")).unwrap();
        assert_eq!(w.detector.workers, 3);
        assert_eq!(parse(&w.to_orbslam3_yaml()).unwrap().detector, w.detector);
        for bad in ["0", "1.5", "-1", "two"] {
            let e = parse(&format!("{ORBSLAM3_TUM3}Detector.Workers: {bad}\n"))
                .unwrap_err()
                .to_string();
            assert!(e.contains("Detector.Workers"), "{bad}: {e}");
        }
        assert_eq!(parse(ORBSLAM3_TUM3).unwrap().detector.imgsz, None);
        let sized = parse(&format!("{ORBSLAM3_TUM3}Detector.ImageSize: 416\n")).unwrap();
        assert_eq!(sized.detector.imgsz, Some(416));
        assert_eq!(parse(&sized.to_orbslam3_yaml()).unwrap().detector, sized.detector);
        for bad in ["400", "0", "2560", "-32", "big"] {
            let e = parse(&format!("{ORBSLAM3_TUM3}Detector.ImageSize: {bad}\n"))
                .unwrap_err()
                .to_string();
            assert!(e.contains("Detector.ImageSize"), "{bad}: {e}");
        }
    }
}
