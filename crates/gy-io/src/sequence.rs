//! A TUM RGB-D sequence folder: `rgb.txt`, `depth.txt` (associated like `associate.py`) or an
//! ORB-SLAM style `associations.txt`, and optionally `groundtruth.txt`.
//!
//! Opening a sequence reads only the lists; images are decoded one frame at a time by
//! [`TumSequence::frames`], so a 30-minute recording never sits in memory at once.

use crate::depth::{DepthImage, TUM_DEPTH_FACTOR};
use crate::file_list::{associate, read_file_list, FileListEntry, DEFAULT_MAX_DIFFERENCE};
use crate::text::{numbered_lines, parse_f64, read_text};
use crate::{IoError, Result, Trajectory};
use image::RgbImage;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SequenceOptions {
    /// Maximum |t_rgb - (t_depth + offset)| for an rgb/depth pair (`associate.py --max_difference`).
    pub max_difference: f64,
    /// Added to depth stamps before association (`associate.py --offset`).
    pub offset: f64,
    /// Raw depth units per metre.
    pub depth_factor: f64,
}

impl Default for SequenceOptions {
    fn default() -> Self {
        SequenceOptions {
            max_difference: DEFAULT_MAX_DIFFERENCE,
            offset: 0.0,
            depth_factor: TUM_DEPTH_FACTOR,
        }
    }
}

/// Where one frame's images are.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRef {
    pub timestamp: f64,
    pub rgb: PathBuf,
    pub depth_timestamp: f64,
    pub depth: PathBuf,
}

/// One decoded RGB-D frame.
#[derive(Debug, Clone)]
pub struct Frame {
    pub index: usize,
    /// The colour image's timestamp (the frame's time, as ORB-SLAM uses it).
    pub timestamp: f64,
    pub depth_timestamp: f64,
    pub rgb: RgbImage,
    pub depth: DepthImage,
}

#[derive(Debug, Clone)]
pub struct TumSequence {
    pub root: PathBuf,
    pub frames: Vec<FrameRef>,
    pub groundtruth: Option<Trajectory>,
    pub options: SequenceOptions,
}

impl TumSequence {
    /// Open a sequence folder. `rgb.txt` + `depth.txt` are preferred; without them,
    /// `associations.txt` (`t_rgb rgb_file t_depth depth_file`) is used.
    pub fn open(root: impl AsRef<Path>, options: SequenceOptions) -> Result<Self> {
        let root = root.as_ref().to_path_buf();
        if !root.is_dir() {
            return Err(IoError::invalid(&root, "not a sequence folder"));
        }
        let rgb_list = root.join("rgb.txt");
        let depth_list = root.join("depth.txt");
        let assoc_list = root.join("associations.txt");
        let frames = if rgb_list.is_file() && depth_list.is_file() {
            let rgb = read_file_list(&rgb_list)?;
            let depth = read_file_list(&depth_list)?;
            Self::associate_lists(&root, &rgb, &depth, &options)
        } else if assoc_list.is_file() {
            Self::read_associations(&root, &assoc_list)?
        } else {
            return Err(IoError::invalid(
                &root,
                "neither rgb.txt + depth.txt nor associations.txt found",
            ));
        };
        if frames.is_empty() {
            return Err(IoError::invalid(&root, "no associated rgb/depth frames"));
        }
        let gt_path = root.join("groundtruth.txt");
        let groundtruth = if gt_path.is_file() {
            Some(Trajectory::read_tum(&gt_path)?)
        } else {
            None
        };
        Ok(TumSequence {
            root,
            frames,
            groundtruth,
            options,
        })
    }

    fn associate_lists(
        root: &Path,
        rgb: &[FileListEntry],
        depth: &[FileListEntry],
        options: &SequenceOptions,
    ) -> Vec<FrameRef> {
        let rgb_stamps: Vec<f64> = rgb.iter().map(|e| e.stamp).collect();
        let depth_stamps: Vec<f64> = depth.iter().map(|e| e.stamp).collect();
        associate(&rgb_stamps, &depth_stamps, options.offset, options.max_difference)
            .into_iter()
            .map(|(i, j)| FrameRef {
                timestamp: rgb[i].stamp,
                rgb: root.join(&rgb[i].fields[0]),
                depth_timestamp: depth[j].stamp,
                depth: root.join(&depth[j].fields[0]),
            })
            .collect()
    }

    fn read_associations(root: &Path, path: &Path) -> Result<Vec<FrameRef>> {
        let text = read_text(path)?;
        let mut frames = Vec::new();
        for (line_no, line) in numbered_lines(&text) {
            let content = line.trim();
            if content.is_empty() || content.starts_with('#') {
                continue;
            }
            let f: Vec<&str> = content.split_whitespace().collect();
            if f.len() < 4 {
                return Err(IoError::parse(
                    path,
                    line_no,
                    format!("expected `t_rgb rgb_file t_depth depth_file`, found {} fields", f.len()),
                ));
            }
            frames.push(FrameRef {
                timestamp: parse_f64(path, line_no, f[0], "rgb timestamp")?,
                rgb: root.join(f[1]),
                depth_timestamp: parse_f64(path, line_no, f[2], "depth timestamp")?,
                depth: root.join(f[3]),
            });
        }
        Ok(frames)
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Decode frame `index`.
    pub fn load_frame(&self, index: usize) -> Result<Frame> {
        let r = &self.frames[index];
        let rgb = image::open(&r.rgb)
            .map_err(|source| IoError::Image {
                path: r.rgb.clone(),
                source,
            })?
            .to_rgb8();
        let depth = DepthImage::load(&r.depth, self.options.depth_factor)?;
        if (rgb.width(), rgb.height()) != (depth.width, depth.height) {
            return Err(IoError::invalid(
                &r.depth,
                format!(
                    "depth is {}x{} but its colour image {} is {}x{}",
                    depth.width,
                    depth.height,
                    r.rgb.display(),
                    rgb.width(),
                    rgb.height()
                ),
            ));
        }
        Ok(Frame {
            index,
            timestamp: r.timestamp,
            depth_timestamp: r.depth_timestamp,
            rgb,
            depth,
        })
    }

    /// Frames in order, each decoded only when the iterator reaches it (skipping with `nth` or
    /// `skip` decodes nothing).
    pub fn frames(&self) -> Frames<'_> {
        Frames {
            sequence: self,
            next: 0,
        }
    }
}

/// Iterator over the frames of a [`TumSequence`], decoding lazily.
#[derive(Debug, Clone)]
pub struct Frames<'a> {
    sequence: &'a TumSequence,
    next: usize,
}

impl Iterator for Frames<'_> {
    type Item = Result<Frame>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.next >= self.sequence.len() {
            return None;
        }
        self.next += 1;
        Some(self.sequence.load_frame(self.next - 1))
    }

    fn nth(&mut self, n: usize) -> Option<Self::Item> {
        self.next = self.next.saturating_add(n).min(self.sequence.len());
        self.next()
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let left = self.sequence.len() - self.next;
        (left, Some(left))
    }
}

impl ExactSizeIterator for Frames<'_> {}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_sequence(dir: &Path) {
        std::fs::create_dir_all(dir.join("rgb")).unwrap();
        std::fs::create_dir_all(dir.join("depth")).unwrap();
        let mut rgb_txt = String::from("# color images\n# timestamp filename\n");
        let mut depth_txt = String::from("# depth maps\n");
        for k in 0..3 {
            let t = 10.0 + k as f64 / 30.0;
            let td = t + 0.005;
            rgb_txt.push_str(&format!("{t:.6} rgb/{t:.6}.png\n"));
            depth_txt.push_str(&format!("{td:.6} depth/{td:.6}.png\r\n"));
            image::RgbImage::from_pixel(8, 6, image::Rgb([k as u8, 2, 3]))
                .save(dir.join(format!("rgb/{t:.6}.png")))
                .unwrap();
            let mut d = DepthImage::new(8, 6, 5000.0);
            d.data[0] = 5000 * (k + 1) as u16;
            d.save_png(dir.join(format!("depth/{td:.6}.png"))).unwrap();
        }
        std::fs::write(dir.join("rgb.txt"), rgb_txt).unwrap();
        std::fs::write(dir.join("depth.txt"), depth_txt).unwrap();
        std::fs::write(dir.join("groundtruth.txt"), "10.0 0 0 0 0 0 0 1\n10.01 0 0 1 0 0 0 1\n").unwrap();
    }

    #[test]
    fn opens_associates_and_decodes_lazily() {
        let dir = tempfile::tempdir().unwrap();
        write_sequence(dir.path());
        let seq = TumSequence::open(dir.path(), SequenceOptions::default()).unwrap();
        assert_eq!(seq.len(), 3);
        assert_eq!(seq.groundtruth.as_ref().unwrap().len(), 2);
        let frames: Vec<Frame> = seq.frames().collect::<Result<_>>().unwrap();
        assert_eq!(frames[2].rgb.get_pixel(0, 0).0, [2, 2, 3]);
        assert_eq!(frames[1].depth.metres(0, 0), Some(2.0));
        assert!((frames[1].depth_timestamp - frames[1].timestamp - 0.005).abs() < 1e-6);
    }

    #[test]
    fn associations_txt_is_used_without_lists() {
        let dir = tempfile::tempdir().unwrap();
        write_sequence(dir.path());
        std::fs::remove_file(dir.path().join("rgb.txt")).unwrap();
        std::fs::remove_file(dir.path().join("depth.txt")).unwrap();
        std::fs::write(
            dir.path().join("associations.txt"),
            "10.000000 rgb/10.000000.png 10.005000 depth/10.005000.png\n",
        )
        .unwrap();
        let seq = TumSequence::open(dir.path(), SequenceOptions::default()).unwrap();
        assert_eq!(seq.len(), 1);
        assert_eq!(seq.load_frame(0).unwrap().depth.metres(0, 0), Some(1.0));
    }

    #[test]
    fn missing_images_and_folders_are_errors_naming_the_path() {
        let dir = tempfile::tempdir().unwrap();
        write_sequence(dir.path());
        std::fs::remove_file(dir.path().join("rgb/10.033333.png")).unwrap();
        let seq = TumSequence::open(dir.path(), SequenceOptions::default()).unwrap();
        let err = seq.load_frame(1).unwrap_err().to_string();
        assert!(err.contains("rgb/10.033333.png"), "{err}");
        // Skipping past the broken frame decodes nothing, so it is no error.
        assert!(seq.frames().nth(2).unwrap().is_ok());
        assert_eq!(seq.frames().skip(1).len(), 2);
        let err = TumSequence::open(dir.path().join("nope"), SequenceOptions::default()).unwrap_err();
        assert!(err.to_string().contains("nope: not a sequence folder"));
    }
}
