//! gyslam's own `Detector.*` settings keys: which detections count as dynamic objects and how
//! the detector runs in the pipeline. ORB-SLAM ignores them, so a settings file with them still
//! runs there.

use super::reader::Reader;
use super::yaml_float;
use crate::opencv_yaml::YamlValue;
use crate::{IoError, Result};
use std::fmt::Write as _;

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

impl DetectorSettings {
    /// The `Detector.*` keys, with comments, for an ORB-SLAM3-layout settings file.
    pub(super) fn write_yaml(&self, out: &mut String) {
        let classes: Vec<String> = self.dynamic_classes.iter().map(|c| c.to_string()).collect();
        let _ = write!(
            out,
            "\n# gyslam: class ids treated as dynamic, the detections' confidence threshold, and how long a\n# frame's detection may take before the frame is tracked without boxes; the network's arithmetic\n# (auto: bf16 on AMX tiles where the CPU has them, else fp32); frames detected at once, a thread each\nDetector.DynamicClasses: [{}]\nDetector.ConfThreshold: {}\nDetector.TimeoutMs: {}\nDetector.Precision: {}\nDetector.Workers: {}\n",
            classes.join(", "),
            yaml_float(self.conf_threshold),
            yaml_float(self.timeout_ms),
            self.precision.name(),
            self.workers
        );
        if let Some(n) = self.imgsz {
            let _ = writeln!(
                out,
                "# the network's input size (default: the size its weights were trained at)\nDetector.ImageSize: {n}"
            );
        }
    }
}

impl Reader<'_> {
    /// The `Detector.*` keys, each checked, defaults where absent: `DynamicClasses` (a sequence
    /// of class ids, or one id), `ConfThreshold` (in [0, 1]), `TimeoutMs` (> 0), `Precision`,
    /// `Workers` (>= 1) and `ImageSize` (a multiple of 32 up to [`MAX_DETECTOR_IMGSZ`]).
    pub(super) fn detector(&self) -> Result<DetectorSettings> {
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
                return Err(self.bad_value(conf_key, format!("`{conf_key}` must be in [0, 1], found {c}")));
            }
        };
        let timeout_key = "Detector.TimeoutMs";
        let timeout_ms = match self.f64(timeout_key)? {
            None => defaults.timeout_ms,
            Some(t) if t > 0.0 => t,
            Some(t) => {
                return Err(self.bad_value(
                    timeout_key,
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
            Some(w) => self.at_least_one(workers_key, w)? as usize,
        };
        let imgsz_key = "Detector.ImageSize";
        let imgsz = match self.u32(imgsz_key)? {
            None => None,
            Some(n) if n % 32 == 0 && (32..=MAX_DETECTOR_IMGSZ).contains(&n) => Some(n as usize),
            Some(n) => {
                return Err(self.bad_value(imgsz_key, format!("`{imgsz_key}` must be a multiple of 32 (the network's stride) from 32 to {MAX_DETECTOR_IMGSZ}, found {n}")));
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
}

#[cfg(test)]
mod tests {
    use super::super::tests::{parse, ORBSLAM3_TUM3};
    use super::*;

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
