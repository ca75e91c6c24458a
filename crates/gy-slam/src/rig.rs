//! The RGB-D camera as tracking sees it: intrinsics, the virtual stereo baseline that turns a
//! depth reading into a right-image coordinate (ORB-SLAM's `mbf`), the close/far depth
//! threshold, and the scale pyramid's factors and per-level measurement variances.

use gy_geom::PinholeCamera;

#[derive(Debug, Clone)]
pub struct Rig {
    pub camera: PinholeCamera,
    /// Baseline times fx, in pixel-metres (`Camera.bf`).
    pub bf: f64,
    /// Points closer than this many metres are "close" (ThDepth x baseline): their depth is
    /// trusted and they get a stereo (u, v, u_right) observation.
    pub th_depth: f64,
    /// `scale_factor^level` for every pyramid level.
    pub scale_factors: Vec<f64>,
    /// `scale^(2 level)`: the variance of a keypoint's position at that level, in pixels².
    pub level_sigma2: Vec<f64>,
    pub log_scale_factor: f64,
    /// Keypoints whose depth reads farther than this (metres) get no depth: infinite unless
    /// [`Rig::with_max_feature_depth`] sets a limit (`RGBD.MaxFeatureDepth`).
    pub max_feature_depth: f64,
    /// Keypoints whose 5 x 5 depth neighbourhood spreads by more than this share of their
    /// depth, with extremes whose disparities a wrong reading would pass the stereo residual
    /// with, get no depth (0: no check); [`Rig::with_depth_edge_ratio`] (`RGBD.DepthEdgeRatio`).
    pub depth_edge_ratio: f64,
    /// A camera that moved more than this many metres since the last frame forgets the depth of
    /// every keypoint on a depth edge, near ones too (infinite: never);
    /// [`Rig::with_depth_edge_travel`] (`RGBD.DepthEdgeTravelSpeed`).
    pub depth_edge_travel: f64,
}

impl Rig {
    /// `th_depth_baselines` is ORB-SLAM's `ThDepth`; the baseline is `bf / fx`.
    pub fn new(camera: PinholeCamera, bf: f64, th_depth_baselines: f64, scale_factor: f64, levels: usize) -> Rig {
        let scale_factors: Vec<f64> = (0..levels).map(|l| scale_factor.powi(l as i32)).collect();
        let level_sigma2 = scale_factors.iter().map(|s| s * s).collect();
        Rig {
            camera,
            bf,
            th_depth: bf / camera.fx * th_depth_baselines,
            scale_factors,
            level_sigma2,
            log_scale_factor: scale_factor.ln(),
            max_feature_depth: f64::INFINITY,
            depth_edge_ratio: 0.0,
            depth_edge_travel: f64::INFINITY,
        }
    }

    /// The rig a settings file describes: camera, `Camera.bf`, `ThDepth`, the ORB pyramid, and
    /// the gyslam depth keys (`RGBD.MaxFeatureDepth`, `RGBD.DepthEdgeRatio`,
    /// `RGBD.DepthEdgeTravelSpeed` over `Camera.fps`).
    pub fn from_settings(settings: &gy_io::Settings) -> Rig {
        Rig::new(
            settings.camera,
            settings.bf,
            settings.th_depth,
            settings.orb.scale_factor,
            settings.orb.n_levels as usize,
        )
        .with_max_feature_depth(settings.max_feature_depth)
        .with_depth_edge_ratio(settings.depth_edge_ratio)
        .with_depth_edge_travel(settings.depth_edge_travel_speed / settings.fps)
    }

    /// Keypoints read farther than `metres` count as having no depth (0: no limit). A
    /// structured-light sensor's far depth comes in coarse steps (a Kinect v1's are 15-25 cm
    /// past 6 m); used as a stereo observation and to place map points, it cost a travelling
    /// camera in the simulator's aisles (docs/BENCHMARKS.md).
    pub fn with_max_feature_depth(mut self, metres: f64) -> Rig {
        self.max_feature_depth = if metres > 0.0 { metres } else { f64::INFINITY };
        self
    }

    /// Keypoints on a far depth edge count as having no depth: those whose 5 x 5 neighbourhood
    /// of depth readings spreads by more than `ratio` of the keypoint's own reading while the
    /// extremes' disparities differ by less than the stereo chi-square bound (0: no check).
    /// A corner where an object's silhouette meets the background reads either surface's
    /// depth; far away, the wrong one still fits the stereo residual (a 1 m error at 8 m is
    /// under a pixel of `u_right`), so the map point lands metres off and is never rejected.
    /// Near, a wrong reading fails the residual, and a right one is kept.
    pub fn with_depth_edge_ratio(mut self, ratio: f64) -> Rig {
        self.depth_edge_ratio = ratio.max(0.0);
        self
    }

    /// With [`Rig::with_depth_edge_ratio`] on, a camera travelling more than `metres_per_frame`
    /// forgets the depth of every keypoint on a depth edge, not only far ones (0: never). A
    /// corner made by a silhouette against the background is no fixed point: it slides along
    /// the edge as the camera translates, so its depth places a map point that is wrong from
    /// the next frame on. A camera that stands or turns sees it hold still, and keeps it.
    pub fn with_depth_edge_travel(mut self, metres_per_frame: f64) -> Rig {
        self.depth_edge_travel = if metres_per_frame > 0.0 {
            metres_per_frame
        } else {
            f64::INFINITY
        };
        self
    }

    /// The virtual stereo baseline in metres (`bf / fx`, ORB-SLAM's `mb`): the least camera
    /// travel that counts as motion along the axis, and between keyframes worth triangulating.
    pub fn baseline(&self) -> f64 {
        self.bf / self.camera.fx
    }

    pub fn levels(&self) -> usize {
        self.scale_factors.len()
    }

    /// The pyramid level at which a point at `distance` metres would be seen, given the largest
    /// distance at which it is still seen at level 0 (ORB-SLAM's `PredictScale`).
    pub fn predict_level(&self, max_distance: f64, distance: f64) -> usize {
        let ratio = max_distance / distance.max(1e-9);
        let level = (ratio.ln() / self.log_scale_factor).ceil();
        level.clamp(0.0, (self.levels() - 1) as f64) as usize
    }

    /// Project camera coordinates to undistorted pixels (tracking works on undistorted
    /// keypoints, so no distortion here); `None` behind the camera.
    #[inline]
    pub fn project(&self, p: &gy_geom::Vec3) -> Option<(f64, f64)> {
        if p.z <= 0.0 {
            return None;
        }
        let c = &self.camera;
        Some((c.fx * p.x / p.z + c.cx, c.fy * p.y / p.z + c.cy))
    }

    /// Whether an undistorted pixel lies in the image.
    #[inline]
    pub fn in_image(&self, u: f64, v: f64) -> bool {
        u >= 0.0 && v >= 0.0 && u < self.camera.width as f64 && v < self.camera.height as f64
    }
}

/// The simulator's (and TUM fr3's) camera with ORB-SLAM's pyramid, for tests.
#[cfg(test)]
pub(crate) fn test_rig() -> Rig {
    let camera = PinholeCamera {
        fx: 535.4,
        fy: 539.2,
        cx: 320.1,
        cy: 247.6,
        width: 640,
        height: 480,
        distortion: Default::default(),
    };
    Rig::new(camera, 40.0, 40.0, 1.2, 8)
}
