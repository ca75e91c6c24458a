//! `gyslam orb extract`.

use crate::cli::{OrbCommand, OrbExtractArgs, OrbSettingsArgs};
use crate::exit::BadInput;
use anyhow::{Context, Result};
use gy_orb::{FeatureMask, GrayImage, OrbExtractor, OrbParams};
use serde::Serialize;
use std::path::Path;

pub fn run(command: OrbCommand) -> Result<()> {
    match command {
        OrbCommand::Extract(args) => extract(args),
    }
}

/// The extractor the settings and flags describe.
pub fn extractor(args: &OrbSettingsArgs) -> Result<OrbExtractor> {
    let mut params = match &args.settings {
        Some(spec) => OrbParams::from(&gy_io::Settings::load_or_preset(spec)?.orb),
        None => OrbParams::default(),
    };
    if let Some(n) = args.features {
        // As the settings' ORBextractor.nFeatures: an extractor asked for nothing is a mistake.
        if n == 0 {
            return Err(BadInput("--features must be at least 1".into()).into());
        }
        params.n_features = n as usize;
    }
    if let Some(f) = args.pool {
        if !(f.is_finite() && f >= 1.0) {
            return Err(BadInput(format!("--pool must be at least 1, got {f}")).into());
        }
        params.pool_factor = Some(f);
    }
    if args.exact_orb_slam {
        params = params.orb_slam();
    }
    if args.threads == 0 {
        return Err(BadInput("--threads must be at least 1".into()).into());
    }
    OrbExtractor::new(params).map_err(|e| BadInput(e.to_string()).into())
}

/// Decode an image file for feature extraction.
pub fn load_gray(path: &Path) -> Result<(image::DynamicImage, GrayImage)> {
    let img = image::open(path).map_err(|e| BadInput(format!("{}: {e}", path.display())))?;
    let gray = GrayImage::from_dynamic(&img).map_err(|e| BadInput(format!("{}: {e}", path.display())))?;
    Ok((img, gray))
}

#[derive(Serialize)]
struct JsonKeyPoint {
    x: f32,
    y: f32,
    level: u8,
    angle: f32,
    response: f32,
    size: f32,
}

#[derive(Serialize)]
struct JsonFeatures {
    keypoints: Vec<JsonKeyPoint>,
    descriptors: Vec<String>,
}

fn extract(args: OrbExtractArgs) -> Result<()> {
    let ex = extractor(&args.orb)?;
    let (img, gray) = load_gray(&args.image)?;
    let mask = match &args.mask {
        Some(p) => {
            let (_, m) = load_gray(p).context("reading the mask")?;
            Some(FeatureMask {
                width: m.width,
                height: m.height,
                data: m.data,
            })
        }
        None => None,
    };
    let t = std::time::Instant::now();
    let features = ex
        .extract(&gray, mask.as_ref(), args.orb.threads)
        .map_err(|e| BadInput(format!("{}: {e}", args.image.display())))?;
    let elapsed = t.elapsed();
    if args.json {
        let out = JsonFeatures {
            keypoints: features
                .keypoints
                .iter()
                .map(|k| JsonKeyPoint {
                    x: k.x,
                    y: k.y,
                    level: k.level,
                    angle: k.angle,
                    response: k.response,
                    size: k.size,
                })
                .collect(),
            descriptors: features
                .descriptors
                .iter()
                .map(|d| d.iter().map(|b| format!("{b:02x}")).collect())
                .collect(),
        };
        println!("{}", serde_json::to_string(&out)?);
    } else {
        let mut per_level = vec![0usize; ex.params().n_levels];
        for k in &features.keypoints {
            per_level[k.level as usize] += 1;
        }
        println!(
            "{}: {}x{}, {} keypoints in {:.2} ms; per level {:?}",
            args.image.display(),
            gray.width,
            gray.height,
            features.keypoints.len(),
            elapsed.as_secs_f64() * 1e3,
            per_level
        );
    }
    if let Some(path) = &args.draw {
        let drawn = gy_orb::draw::draw_keypoints(&img.to_rgb8(), &features.keypoints);
        drawn
            .save(path)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
