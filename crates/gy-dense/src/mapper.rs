//! The dense mapping thread (GY-SLAM §3.1.3): keyframes in, a static cloud, an occupancy octree
//! and a 2D grid out.
//!
//! Each keyframe is back-projected without its dynamic pixels, cleaned (statistical filter,
//! voxel grid) and kept as a *local* cloud in its camera frame, so the global cloud can be
//! rebuilt from the corrected keyframe poses once bundle adjustment (or a loop closure) has
//! moved them. The octree is filled live, keyframe by keyframe; at the end it is rebuilt only
//! when some keyframe moved by more than a fraction of a cell since it was inserted.
//!
//! The thread never stalls tracking: keyframes wait in a bounded queue and are dropped (and
//! counted) when it is full. `--sequential` runs do the same work in line, bit-reproducibly.

use std::collections::HashMap;
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::thread::JoinHandle;
use std::time::Instant;

use gy_geom::{PinholeCamera, Se3};
use nalgebra::Vector3;
use rayon::prelude::*;
use serde::Serialize;

use crate::backproject::{back_project, BackProjection, KeyframeImage};
use crate::cloud::PointCloud;
use crate::floor::{estimate_floor, FloorFrame, Vec3};
use crate::grid::{GridOptions, OccupancyGrid, FREE, OCCUPIED, UNKNOWN};
use crate::octree::OcTree;
use crate::sor::statistical_outlier_removal;
use crate::voxel::voxel_grid;

/// Where the grid's floor comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FloorSource {
    /// Fitted to the dense cloud near the keyframes' mean "down" axis.
    Fitted,
    /// Perpendicular to the keyframes' mean "down" axis, this far (m) below the first
    /// keyframe's camera: a camera mounted on a robot at a known height.
    CameraHeight(f64),
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DenseOptions {
    pub back_projection: BackProjection,
    /// Per-keyframe statistical outlier removal `(mean_k, std_mul)`; `None` turns it off.
    pub sor: Option<(usize, f64)>,
    /// Voxel leaf (m) of the local clouds and of the global cloud.
    pub cloud_leaf: f32,
    /// Octree resolution (m).
    pub octree_resolution: f64,
    pub grid: GridOptions,
    pub floor: FloorSource,
    /// Keyframes that may wait for the thread; more are dropped.
    pub queue: usize,
}

impl Default for DenseOptions {
    fn default() -> Self {
        DenseOptions {
            back_projection: BackProjection::default(),
            sor: Some((50, 1.0)),
            cloud_leaf: 0.02,
            octree_resolution: 0.05,
            grid: GridOptions::default(),
            floor: FloorSource::Fitted,
            queue: 8,
        }
    }
}

/// One keyframe handed to the mapper.
pub struct KeyframeInput {
    /// The SLAM map it belongs to (a new map after tracking is lost has a new frame).
    pub map: usize,
    pub id: u32,
    pub camera_to_world: Se3,
    pub width: usize,
    pub height: usize,
    /// RGB8, row-major.
    pub rgb: Vec<u8>,
    /// Metres; 0 or non-finite: no reading.
    pub depth: Vec<f32>,
    /// Dynamic boxes `x0 y0 x1 y1`, pixels.
    pub boxes: Vec<[f32; 4]>,
}

/// A keyframe's cleaned cloud in its camera frame.
struct LocalCloud {
    map: usize,
    id: u32,
    inserted_pose: Se3,
    cloud: PointCloud,
    /// The cloud at octree resolution: what the rays are cast to.
    scan: Vec<[f32; 3]>,
}

/// What the mapper did, for stats.json.
#[derive(Debug, Clone, Default, Serialize)]
pub struct DenseStats {
    pub keyframes_received: usize,
    /// Keyframes dropped because the thread was behind.
    pub keyframes_dropped: usize,
    pub keyframes_mapped: usize,
    /// Keyframes whose colour and depth images differ in size: not mapped.
    pub keyframes_invalid: usize,
    /// Mapped keyframes of earlier SLAM maps (another frame): left out of the outputs.
    pub keyframes_other_maps: usize,
    /// Keyframes culled by local mapping: kept at the pose they had when mapped.
    pub keyframes_culled: usize,
    /// Pixels (at the stride) dropped as dynamic objects.
    pub dynamic_pixels: usize,
    pub points_back_projected: usize,
    pub points_after_sor: usize,
    pub points_local: usize,
    pub cloud_points: usize,
    pub octree_nodes: usize,
    pub octree_resolution: f64,
    /// Whether the octree was rebuilt from corrected poses at the end.
    pub octree_rebuilt: bool,
    /// The largest correction of a keyframe pose since it was mapped: metres, degrees.
    pub max_correction_m: f64,
    pub max_correction_deg: f64,
    /// Median time the thread spent on a keyframe (ms).
    pub ms_per_keyframe: f64,
    /// Time to rebuild the cloud, octree and grid at the end (ms).
    pub finish_ms: f64,
    pub floor: String,
    pub floor_support: usize,
    /// The floor plane `normal . p + offset = 0` in the SLAM world frame (normal up): the
    /// first keyframe's camera, at the origin, is `offset` metres above the floor.
    pub floor_normal: [f64; 3],
    pub floor_offset: f64,
    pub grid_width: usize,
    pub grid_height: usize,
    pub grid_occupied: usize,
    pub grid_free: usize,
    pub grid_unknown: usize,
}

/// The mapper's products.
pub struct DenseResult {
    /// World frame (the SLAM map's), coloured.
    pub cloud: PointCloud,
    pub octree: OcTree,
    /// `None` when nothing was mapped.
    pub grid: Option<OccupancyGrid>,
    /// Camera centres of the keyframes used, world frame (for previews).
    pub keyframe_centres: Vec<[f64; 3]>,
    pub stats: DenseStats,
}

/// The dense map being built (used in line, or owned by [`DenseMapper`]'s thread).
pub struct DenseMap {
    camera: PinholeCamera,
    options: DenseOptions,
    local: Vec<LocalCloud>,
    tree: OcTree,
    /// The SLAM map the live octree belongs to.
    tree_map: Option<usize>,
    keyframe_ms: Vec<f64>,
    stats: DenseStats,
}

impl DenseMap {
    pub fn new(camera: PinholeCamera, options: DenseOptions) -> DenseMap {
        DenseMap {
            camera,
            tree: OcTree::new(options.octree_resolution),
            options,
            local: Vec::new(),
            tree_map: None,
            keyframe_ms: Vec::new(),
            stats: DenseStats::default(),
        }
    }

    pub fn add_keyframe(&mut self, kf: KeyframeInput) {
        let start = Instant::now();
        let pixels = kf.width * kf.height;
        if kf.depth.len() != pixels || kf.rgb.len() != pixels * 3 {
            // Colour and depth of different sizes (an unregistered sequence): nothing to map.
            self.stats.keyframes_invalid += 1;
            return;
        }
        let image = KeyframeImage {
            width: kf.width,
            height: kf.height,
            rgb: &kf.rgb,
            depth: &kf.depth,
            boxes: &kf.boxes,
        };
        let KeyframeClouds {
            raw,
            dynamic,
            points_after_sor,
            cloud,
            scan,
            ..
        } = keyframe_clouds(&image, &self.camera, &self.options);
        self.stats.dynamic_pixels += dynamic;
        self.stats.points_back_projected += raw.len();
        self.stats.points_after_sor += points_after_sor;
        self.stats.points_local += cloud.len();
        if self.tree_map != Some(kf.map) {
            // A new SLAM map has a new world frame: the live octree starts over.
            self.tree = OcTree::new(self.options.octree_resolution);
            self.tree_map = Some(kf.map);
        }
        insert_scan(&mut self.tree, &scan, &kf.camera_to_world);
        self.local.push(LocalCloud {
            map: kf.map,
            id: kf.id,
            inserted_pose: kf.camera_to_world,
            cloud,
            scan,
        });
        self.stats.keyframes_mapped += 1;
        self.keyframe_ms.push(start.elapsed().as_secs_f64() * 1e3);
    }

    /// The live octree (world frame of the latest SLAM map).
    pub fn octree(&self) -> &OcTree {
        &self.tree
    }

    /// Rebuild the outputs of SLAM map `active` from the final keyframe poses (`corrected`:
    /// camera-to-world by keyframe id; keyframes missing there were culled and keep the pose
    /// they were mapped with).
    pub fn finish(mut self, corrected: &HashMap<u32, Se3>, active: usize) -> DenseResult {
        let start = Instant::now();
        let max_range = self.options.back_projection.max_depth as f64;
        let mut used: Vec<(&LocalCloud, Se3)> = Vec::new();
        let (mut max_m, mut max_rad) = (0.0f64, 0.0f64);
        for local in &self.local {
            if local.map != active {
                self.stats.keyframes_other_maps += 1;
                continue;
            }
            let pose = match corrected.get(&local.id) {
                Some(p) => *p,
                None => {
                    self.stats.keyframes_culled += 1;
                    local.inserted_pose
                }
            };
            let delta = local.inserted_pose.inverse() * pose;
            max_m = max_m.max(delta.translation.vector.norm());
            max_rad = max_rad.max(delta.rotation.angle());
            used.push((local, pose));
        }
        self.stats.max_correction_m = max_m;
        self.stats.max_correction_deg = max_rad.to_degrees();

        let mut merged = PointCloud::colored();
        for (local, pose) in &used {
            merged.extend(&local.cloud.transformed(pose));
        }
        let leaf = self.options.cloud_leaf;
        let cloud = if merged.is_empty() {
            merged
        } else {
            voxel_grid(&merged, [leaf; 3]).unwrap_or(merged)
        };

        // A keyframe moved by a quarter cell (at the far end of its rays) changes cells.
        let tolerance = self.options.octree_resolution / 4.0;
        let stale = self.tree_map != Some(active) || max_m + max_rad * max_range > tolerance;
        let tree = if stale {
            let mut tree = OcTree::new(self.options.octree_resolution);
            // Ray casting reads nothing but the resolution: do it in parallel, then apply the
            // updates in keyframe order so the result is the same as a serial run.
            let scans: Vec<_> = used
                .par_iter()
                .map(|(local, pose)| {
                    let (points, origin) = world_scan(&local.scan, pose);
                    tree.scan_cells(&points, origin, -1.0)
                })
                .collect();
            for (free, occupied) in scans {
                for k in free {
                    tree.update(k, false);
                }
                for k in occupied {
                    tree.update(k, true);
                }
            }
            tree.prune();
            tree
        } else {
            let mut tree = std::mem::replace(&mut self.tree, OcTree::new(self.options.octree_resolution));
            tree.prune();
            tree
        };
        self.stats.octree_rebuilt = stale;

        let centres: Vec<[f64; 3]> = used
            .iter()
            .map(|(_, p)| {
                let t = p.translation.vector;
                [t.x, t.y, t.z]
            })
            .collect();
        let floor = self.floor(&cloud, &used);
        let grid = floor.map(|f| OccupancyGrid::from_octree(&tree, f, &self.options.grid));
        let stats = &mut self.stats;
        stats.cloud_points = cloud.len();
        stats.octree_nodes = tree.size();
        stats.octree_resolution = tree.resolution();
        stats.ms_per_keyframe = median(&mut self.keyframe_ms);
        if let Some(g) = &grid {
            stats.floor = g.floor.source.to_string();
            stats.floor_support = g.floor.support;
            stats.floor_normal = g.floor.normal.into();
            stats.floor_offset = g.floor.offset;
            stats.grid_width = g.width;
            stats.grid_height = g.height;
            stats.grid_occupied = g.count(OCCUPIED);
            stats.grid_free = g.count(FREE);
            stats.grid_unknown = g.count(UNKNOWN);
        } else {
            stats.floor = "none".to_string();
        }
        stats.finish_ms = start.elapsed().as_secs_f64() * 1e3;
        DenseResult {
            cloud,
            octree: tree,
            grid,
            keyframe_centres: centres,
            stats: self.stats,
        }
    }

    /// The floor frame: gravity guessed as the keyframes' mean camera y axis (image "down"),
    /// the grid's x axis along the first keyframe's view.
    fn floor(&self, cloud: &PointCloud, used: &[(&LocalCloud, Se3)]) -> Option<FloorFrame> {
        let (_, first) = used.first()?;
        let down = used
            .iter()
            .map(|(_, p)| p.rotation * Vector3::y())
            .sum::<Vec3>()
            .try_normalize(1e-9)?;
        let forward = first.rotation * Vector3::z();
        match self.options.floor {
            FloorSource::Fitted => estimate_floor(cloud, down, forward),
            FloorSource::CameraHeight(h) => {
                let c = first.translation.vector;
                // up . p + offset = 0 at the point h below the first camera.
                let foot = c + down * h;
                Some(FloorFrame::new(-down, down.dot(&foot), forward, "given", 0))
            }
        }
    }
}

/// One keyframe through the thread's per-keyframe stages.
pub struct KeyframeClouds {
    /// The back-projection (camera frame), before any filter.
    pub raw: PointCloud,
    /// Pixels dropped as dynamic.
    pub dynamic: usize,
    pub points_after_sor: usize,
    /// The local cloud: statistical filter, then the cloud's voxel grid.
    pub cloud: PointCloud,
    /// The local cloud at octree resolution: what the rays are cast to.
    pub scan: Vec<[f32; 3]>,
    /// Stage times (ms): back-projection, statistical filter, both voxel grids.
    pub ms: [f64; 3],
}

/// Back-project a keyframe, filter it and down-sample it as the mapping thread does.
pub fn keyframe_clouds(image: &KeyframeImage, camera: &PinholeCamera, options: &DenseOptions) -> KeyframeClouds {
    let start = Instant::now();
    let (raw, dynamic) = back_project(image, camera, &options.back_projection);
    let t_back_project = start.elapsed();
    // Both filters only fail on an empty cloud (or bad parameters): keep what there is.
    let sor = match options.sor {
        Some((k, s)) if raw.len() > k => statistical_outlier_removal(&raw, k, s).ok(),
        _ => None,
    };
    let cleaned = sor.as_ref().unwrap_or(&raw);
    let t_sor = start.elapsed();
    let leaf = options.cloud_leaf;
    let cloud = voxel_grid(cleaned, [leaf; 3]).unwrap_or_else(|_| cleaned.clone());
    let res = options.octree_resolution as f32;
    let scan = voxel_grid(&cloud, [res; 3]).map(|c| c.points).unwrap_or_default();
    let t_voxel = start.elapsed();
    let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
    KeyframeClouds {
        points_after_sor: cleaned.len(),
        dynamic,
        cloud,
        scan,
        ms: [ms(t_back_project), ms(t_sor - t_back_project), ms(t_voxel - t_sor)],
        raw,
    }
}

/// A camera-frame scan moved into the world, and the camera centre its rays start from.
pub fn world_scan(scan: &[[f32; 3]], camera_to_world: &Se3) -> (Vec<[f32; 3]>, [f32; 3]) {
    let points = scan
        .iter()
        .map(|p| crate::cloud::transform(camera_to_world, p))
        .collect();
    let t = camera_to_world.translation.vector;
    (points, [t.x as f32, t.y as f32, t.z as f32])
}

fn insert_scan(tree: &mut OcTree, scan: &[[f32; 3]], camera_to_world: &Se3) {
    let (points, origin) = world_scan(scan, camera_to_world);
    tree.insert_point_cloud(&points, origin, -1.0);
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The dense mapping thread, or the same work in line for `--sequential` runs.
pub struct DenseMapper {
    inner: Inner,
    received: usize,
    dropped: usize,
}

enum Inner {
    Inline(Box<DenseMap>),
    Thread {
        sender: SyncSender<KeyframeInput>,
        handle: JoinHandle<DenseMap>,
    },
}

impl DenseMapper {
    /// `threaded`: run on its own thread with a queue of `options.queue` keyframes.
    pub fn new(camera: PinholeCamera, options: DenseOptions, threaded: bool) -> DenseMapper {
        let map = DenseMap::new(camera, options);
        let inner = if threaded {
            let (sender, receiver): (_, Receiver<KeyframeInput>) = sync_channel(options.queue.max(1));
            let handle = std::thread::Builder::new()
                .name("dense-mapping".into())
                .spawn(move || {
                    let mut map = map;
                    for kf in receiver {
                        map.add_keyframe(kf);
                    }
                    map
                })
                .expect("spawning the dense mapping thread");
            Inner::Thread { sender, handle }
        } else {
            Inner::Inline(Box::new(map))
        };
        DenseMapper {
            inner,
            received: 0,
            dropped: 0,
        }
    }

    /// Hand over a keyframe; `false` when it was dropped because the thread is behind.
    pub fn submit(&mut self, kf: KeyframeInput) -> bool {
        self.received += 1;
        match &mut self.inner {
            Inner::Inline(map) => {
                map.add_keyframe(kf);
                true
            }
            Inner::Thread { sender, .. } => match sender.try_send(kf) {
                Ok(()) => true,
                Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                    self.dropped += 1;
                    false
                }
            },
        }
    }

    /// Wait for the queue to drain, then build the outputs (see [`DenseMap::finish`]).
    pub fn finish(self, corrected: &HashMap<u32, Se3>, active: usize) -> DenseResult {
        let map = match self.inner {
            Inner::Inline(map) => *map,
            Inner::Thread { sender, handle } => {
                drop(sender);
                match handle.join() {
                    Ok(map) => map,
                    Err(panic) => std::panic::resume_unwind(panic),
                }
            }
        };
        let mut result = map.finish(corrected, active);
        result.stats.keyframes_received = self.received;
        result.stats.keyframes_dropped = self.dropped;
        result
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gy_geom::Distortion;
    use nalgebra::{Translation3, UnitQuaternion};

    /// A camera 1 m above a floor (y = 1 in the camera frame), looking along z at a wall at
    /// z = 3; a box (obstacle) stands on the floor at z 1.5-1.8.
    fn render(pose: &Se3, camera: &PinholeCamera) -> Vec<f32> {
        let (w, h) = (camera.width as usize, camera.height as usize);
        let mut depth = vec![0.0f32; w * h];
        let origin = pose.translation.vector;
        for y in 0..h {
            for x in 0..w {
                let dir_cam = Vector3::new(
                    (x as f64 - camera.cx) / camera.fx,
                    (y as f64 - camera.cy) / camera.fy,
                    1.0,
                );
                let dir = pose.rotation * dir_cam;
                let mut best = f64::INFINITY;
                // Floor y = 1, wall z = 3, obstacle front face z = 1.5 for x in -0.3..0.3, y in 0.6..1.
                for (axis, value) in [(1usize, 1.0), (2, 3.0), (2, 1.5)] {
                    let t = (value - origin[axis]) / dir[axis];
                    if t <= 0.0 {
                        continue;
                    }
                    let p = origin + dir * t;
                    let obstacle = axis == 2 && value == 1.5;
                    let ok = !obstacle || (p.x.abs() <= 0.3 && p.y >= 0.6 && p.y <= 1.0);
                    if ok && t < best {
                        best = t;
                    }
                }
                if best.is_finite() {
                    // dir_cam has z = 1, so the ray parameter is the depth.
                    depth[y * w + x] = best as f32;
                }
            }
        }
        depth
    }

    fn camera() -> PinholeCamera {
        PinholeCamera {
            fx: 80.0,
            fy: 80.0,
            cx: 40.0,
            // A high principal point: the view tilts down to the floor, as a robot's camera.
            cy: 15.0,
            width: 80,
            height: 60,
            distortion: Distortion::default(),
        }
    }

    fn keyframe(id: u32, pose: Se3, boxes: Vec<[f32; 4]>) -> KeyframeInput {
        let c = camera();
        KeyframeInput {
            map: 0,
            id,
            camera_to_world: pose,
            width: 80,
            height: 60,
            rgb: vec![100; 80 * 60 * 3],
            depth: render(&pose, &c),
            boxes,
        }
    }

    fn options() -> DenseOptions {
        DenseOptions {
            back_projection: BackProjection {
                stride: 1,
                masking: crate::backproject::Masking::BoxDepth,
                ..BackProjection::default()
            },
            grid: GridOptions {
                robot_radius: 0.0,
                ..GridOptions::default()
            },
            ..DenseOptions::default()
        }
    }

    #[test]
    fn a_floor_a_wall_and_an_obstacle_become_cloud_octree_and_grid() {
        let poses = [
            Se3::identity(),
            Se3::from_parts(
                Translation3::new(0.2, 0.0, 0.1),
                UnitQuaternion::from_euler_angles(0.0, 0.1, 0.0),
            ),
        ];
        let mut mapper = DenseMapper::new(camera(), options(), true);
        for (i, p) in poses.iter().enumerate() {
            assert!(mapper.submit(keyframe(i as u32, *p, Vec::new())));
        }
        let corrected: HashMap<u32, Se3> = poses.iter().enumerate().map(|(i, p)| (i as u32, *p)).collect();
        let result = mapper.finish(&corrected, 0);
        let s = &result.stats;
        assert_eq!(
            (s.keyframes_received, s.keyframes_mapped, s.keyframes_dropped),
            (2, 2, 0)
        );
        assert!(!s.octree_rebuilt, "no pose moved");
        assert!(result.cloud.len() > 1000);
        for p in &result.cloud.points {
            let on_surface = (p[1] - 1.0).abs() < 0.03
                || (p[2] - 3.0).abs() < 0.03
                || ((p[2] - 1.5).abs() < 0.03 && p[0].abs() < 0.33);
            assert!(on_surface, "{p:?}");
        }
        let grid = result.grid.expect("a grid");
        assert_eq!(grid.floor.source, "fitted");
        assert!((grid.floor.height(&Vec3::new(0.0, 1.0, 2.0))).abs() < 0.02);
        // The obstacle's cells are occupied, the floor between camera and obstacle is free.
        let cell = |x: f64, z: f64| {
            let (u, v) = grid.floor.planar(&Vec3::new(x, 1.0, z));
            grid.cells[grid.cell_at(u, v).expect("inside the grid")]
        };
        assert_eq!(cell(0.0, 1.52), OCCUPIED);
        assert_eq!(cell(0.0, 1.0), FREE);
        assert_eq!(cell(0.0, 3.02), OCCUPIED, "the wall (its cell starts at z = 3)");

        // The same run with a moved pose rebuilds the octree from the corrected one.
        let mut mapper = DenseMapper::new(camera(), options(), false);
        for (i, p) in poses.iter().enumerate() {
            mapper.submit(keyframe(i as u32, *p, Vec::new()));
        }
        let mut moved = corrected.clone();
        moved.insert(
            1,
            Se3::from_parts(Translation3::new(0.0, 0.0, 0.3), UnitQuaternion::identity()) * poses[1],
        );
        moved.remove(&0);
        let result = mapper.finish(&moved, 0);
        assert!(result.stats.octree_rebuilt);
        assert_eq!(result.stats.keyframes_culled, 1);
        assert!((result.stats.max_correction_m - 0.3).abs() < 0.05);
    }

    #[test]
    fn a_busy_thread_drops_keyframes_and_counts_them() {
        let options = DenseOptions { queue: 1, ..options() };
        let frames: Vec<KeyframeInput> = (0..40).map(|i| keyframe(i, Se3::identity(), Vec::new())).collect();
        let mut mapper = DenseMapper::new(camera(), options, true);
        // Submitting takes microseconds, mapping a keyframe milliseconds: the queue overflows.
        let accepted = frames.into_iter().map(|kf| mapper.submit(kf)).filter(|&a| a).count();
        let s = mapper.finish(&HashMap::new(), 0).stats;
        assert_eq!(s.keyframes_received, 40);
        assert_eq!(s.keyframes_mapped, accepted);
        assert_eq!(s.keyframes_mapped + s.keyframes_dropped, 40);
        assert!(s.keyframes_dropped > 0, "{s:?}");
    }

    #[test]
    fn dynamic_boxes_and_other_maps_stay_out() {
        let mut map = DenseMap::new(camera(), options());
        map.add_keyframe(keyframe(0, Se3::identity(), vec![[0.0, 0.0, 80.0, 60.0]]));
        let mut other = keyframe(0, Se3::identity(), Vec::new());
        other.map = 1;
        map.add_keyframe(other);
        // The first keyframe's box covers the image: its pixels behind the object depth are
        // kept (the wall), the rest dropped.
        let result = map.finish(&HashMap::new(), 1);
        assert!(result.stats.dynamic_pixels > 0);
        assert_eq!(result.stats.keyframes_other_maps, 1);
        assert!(!result.stats.octree_rebuilt, "the live octree already holds map 1 only");
        let empty = DenseMap::new(camera(), options()).finish(&HashMap::new(), 0);
        assert!(empty.cloud.is_empty() && empty.grid.is_none() && empty.octree.is_empty());
    }
}
