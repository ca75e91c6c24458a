//! The 2D occupancy grid for navigation, from the octree: a cell is occupied when an occupied
//! voxel above it lies between the obstacle-clearance height and the robot's working height,
//! free when the octree knows its column (free rays, or the floor itself) and nothing blocks
//! it; small occupied speckles are removed and obstacles grown by the robot's radius. Written
//! as ROS map_server files (trinary PGM + YAML) and a PNG preview.

use std::io::Write;
use std::path::Path;

use crate::error::{DenseError, Result};
use crate::floor::{FloorFrame, Vec3};
use crate::octree::OcTree;

/// map_server's trinary values.
pub const OCCUPIED: u8 = 0;
pub const FREE: u8 = 254;
pub const UNKNOWN: u8 = 205;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridOptions {
    /// Obstacles start at this height above the floor (m): the robot drives over anything
    /// lower (and floor noise stays out).
    pub min_height: f64,
    /// Obstacles end at this height (m): the robot's working height plus a 0.1 m margin.
    pub max_height: f64,
    /// Occupied cells are grown by this radius (m); 0 keeps them as seen.
    pub robot_radius: f64,
    /// Occupied 8-connected blobs of fewer cells are removed as noise.
    pub min_speckle_cells: usize,
}

impl Default for GridOptions {
    fn default() -> Self {
        GridOptions {
            min_height: 0.1,
            max_height: 1.1,
            robot_radius: 0.15,
            min_speckle_cells: 3,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyGrid {
    pub width: usize,
    pub height: usize,
    pub resolution: f64,
    /// Grid-frame coordinates of the lower-left corner of cell (0, 0) (ROS's `origin`).
    pub origin: [f64; 2],
    /// Row-major from the bottom row (ROS's OccupancyGrid order): OCCUPIED, FREE or UNKNOWN.
    pub cells: Vec<u8>,
    pub floor: FloorFrame,
    /// Occupied blobs removed as speckles.
    pub speckles_removed: usize,
}

impl OccupancyGrid {
    /// Project `tree` onto the floor frame.
    pub fn from_octree(tree: &OcTree, floor: FloorFrame, options: &GridOptions) -> OccupancyGrid {
        let res = tree.resolution();
        // Per planar cell: 1 = known, 2 = occupied (in the height band).
        let mut marks: std::collections::HashMap<(i64, i64), u8> = std::collections::HashMap::new();
        for leaf in tree.leaves() {
            let occupied = tree.is_occupied_log_odds(leaf.log_odds);
            let n = leaf.cells() as i64;
            // A pruned leaf stands for n^3 finest cells; visit each (their heights differ).
            let corner = leaf
                .key
                .map(|k| (k as i64 - crate::octree::TREE_MAX_VAL as i64) as f64 * res);
            for i in 0..n {
                for j in 0..n {
                    for k in 0..n {
                        let c = Vec3::new(
                            corner[0] + (i as f64 + 0.5) * res,
                            corner[1] + (j as f64 + 0.5) * res,
                            corner[2] + (k as f64 + 0.5) * res,
                        );
                        let h = floor.height(&c);
                        if h > options.max_height {
                            continue;
                        }
                        let (x, y) = floor.planar(&c);
                        let key = ((x / res).floor() as i64, (y / res).floor() as i64);
                        let mark = if occupied && h >= options.min_height { 2 } else { 1 };
                        let m = marks.entry(key).or_insert(0);
                        *m = (*m).max(mark);
                    }
                }
            }
        }
        if marks.is_empty() {
            return OccupancyGrid {
                width: 0,
                height: 0,
                resolution: res,
                origin: [0.0, 0.0],
                cells: Vec::new(),
                floor,
                speckles_removed: 0,
            };
        }
        let min_x = marks.keys().map(|k| k.0).min().unwrap();
        let max_x = marks.keys().map(|k| k.0).max().unwrap();
        let min_y = marks.keys().map(|k| k.1).min().unwrap();
        let max_y = marks.keys().map(|k| k.1).max().unwrap();
        let (width, height) = ((max_x - min_x + 1) as usize, (max_y - min_y + 1) as usize);
        let mut cells = vec![UNKNOWN; width * height];
        for (&(x, y), &m) in &marks {
            cells[(y - min_y) as usize * width + (x - min_x) as usize] = if m == 2 { OCCUPIED } else { FREE };
        }
        let mut grid = OccupancyGrid {
            width,
            height,
            resolution: res,
            origin: [min_x as f64 * res, min_y as f64 * res],
            cells,
            floor,
            speckles_removed: 0,
        };
        grid.speckles_removed = grid.remove_speckles(options.min_speckle_cells);
        grid.dilate(options.robot_radius);
        grid
    }

    pub fn count(&self, value: u8) -> usize {
        self.cells.iter().filter(|&&c| c == value).count()
    }

    /// Set occupied 8-connected blobs smaller than `min_cells` free; returns how many went.
    fn remove_speckles(&mut self, min_cells: usize) -> usize {
        let (w, h) = (self.width, self.height);
        let mut seen = vec![false; w * h];
        let mut removed = 0;
        for start in 0..w * h {
            if seen[start] || self.cells[start] != OCCUPIED {
                continue;
            }
            let mut blob = vec![start];
            seen[start] = true;
            let mut i = 0;
            while i < blob.len() {
                let (x, y) = ((blob[i] % w) as i64, (blob[i] / w) as i64);
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        let (nx, ny) = (x + dx, y + dy);
                        if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                            continue;
                        }
                        let n = ny as usize * w + nx as usize;
                        if !seen[n] && self.cells[n] == OCCUPIED {
                            seen[n] = true;
                            blob.push(n);
                        }
                    }
                }
                i += 1;
            }
            if blob.len() < min_cells {
                removed += 1;
                for c in blob {
                    self.cells[c] = FREE;
                }
            }
        }
        removed
    }

    /// Grow occupied cells by `radius` metres (a disc of cells).
    fn dilate(&mut self, radius: f64) {
        let r = (radius / self.resolution).floor() as i64;
        if r <= 0 {
            return;
        }
        let (w, h) = (self.width as i64, self.height as i64);
        let source = self.cells.clone();
        let offsets: Vec<(i64, i64)> = (-r..=r)
            .flat_map(|dy| (-r..=r).map(move |dx| (dx, dy)))
            .filter(|(dx, dy)| dx * dx + dy * dy <= r * r)
            .collect();
        for y in 0..h {
            for x in 0..w {
                if source[(y * w + x) as usize] != OCCUPIED {
                    continue;
                }
                for (dx, dy) in &offsets {
                    let (nx, ny) = (x + dx, y + dy);
                    if nx >= 0 && ny >= 0 && nx < w && ny < h {
                        self.cells[(ny * w + nx) as usize] = OCCUPIED;
                    }
                }
            }
        }
    }

    /// The cell holding grid-frame point (x, y), if inside.
    pub fn cell_at(&self, x: f64, y: f64) -> Option<usize> {
        let cx = ((x - self.origin[0]) / self.resolution).floor();
        let cy = ((y - self.origin[1]) / self.resolution).floor();
        (cx >= 0.0 && cy >= 0.0 && (cx as usize) < self.width && (cy as usize) < self.height)
            .then(|| cy as usize * self.width + cx as usize)
    }

    /// The PGM bytes map_server reads: P5, top row first (the bottom row of the grid last).
    pub fn pgm_bytes(&self) -> Vec<u8> {
        let mut out = format!(
            "P5\n# gyslam occupancy grid, {} m/cell\n{} {}\n255\n",
            self.resolution, self.width, self.height
        )
        .into_bytes();
        for row in (0..self.height).rev() {
            out.extend_from_slice(&self.cells[row * self.width..(row + 1) * self.width]);
        }
        out
    }

    /// The map_server YAML for image `image_name` (next to it).
    pub fn yaml_text(&self, image_name: &str) -> String {
        let f = &self.floor;
        format!(
            "image: {image_name}\nmode: trinary\nresolution: {}\norigin: [{:.6}, {:.6}, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n\
             # The map frame in the SLAM world frame (gyslam): x axis [{:.6}, {:.6}, {:.6}], y axis [{:.6}, {:.6}, {:.6}],\n\
             # floor normal (up) [{:.6}, {:.6}, {:.6}], floor plane normal.p + {:.6} = 0 ({}).\n",
            self.resolution,
            self.origin[0],
            self.origin[1],
            f.x_axis.x,
            f.x_axis.y,
            f.x_axis.z,
            f.y_axis.x,
            f.y_axis.y,
            f.y_axis.z,
            f.normal.x,
            f.normal.y,
            f.normal.z,
            f.offset,
            f.source
        )
    }

    /// Write `dir/name.pgm` and `dir/name.yaml`.
    pub fn write_map_server(&self, dir: &Path, name: &str) -> Result<()> {
        let pgm = dir.join(format!("{name}.pgm"));
        std::fs::write(&pgm, self.pgm_bytes()).map_err(|e| DenseError::write(&pgm, e))?;
        let yaml = dir.join(format!("{name}.yaml"));
        let mut file = std::fs::File::create(&yaml).map_err(|e| DenseError::write(&yaml, e))?;
        file.write_all(self.yaml_text(&format!("{name}.pgm")).as_bytes())
            .map_err(|e| DenseError::write(&yaml, e))
    }
}

/// Read a P5 PGM (as map_server would): width, height and rows top first.
pub fn read_pgm(path: &Path) -> Result<(usize, usize, Vec<u8>)> {
    let bytes = std::fs::read(path).map_err(|e| DenseError::io(path, e))?;
    let err = |m: &str| DenseError::format(path, m.to_string());
    let mut fields = Vec::new();
    let mut pos = 0;
    while fields.len() < 4 {
        while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        if pos < bytes.len() && bytes[pos] == b'#' {
            while pos < bytes.len() && bytes[pos] != b'\n' {
                pos += 1;
            }
            continue;
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        if start == pos {
            return Err(err("truncated PGM header"));
        }
        fields.push(String::from_utf8_lossy(&bytes[start..pos]).to_string());
    }
    pos += 1;
    if fields[0] != "P5" || fields[3] != "255" {
        return Err(err("not an 8-bit binary PGM (P5, maxval 255)"));
    }
    let (w, h) = (
        fields[1].parse::<usize>().map_err(|_| err("bad width"))?,
        fields[2].parse::<usize>().map_err(|_| err("bad height"))?,
    );
    let data = bytes.get(pos..pos + w * h).ok_or_else(|| err("truncated PGM data"))?;
    Ok((w, h, data.to_vec()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A floor at z = 0 (z up) with a wall at x = 1 and a 2 cm pebble, scanned from above.
    fn room() -> OcTree {
        let mut tree = OcTree::new(0.05);
        let mut points = Vec::new();
        for i in 0..40 {
            for j in 0..40 {
                points.push([i as f32 * 0.05 - 1.0 + 0.025, j as f32 * 0.05 - 1.0 + 0.025, 0.02]);
            }
        }
        for j in 0..40 {
            for k in 0..20 {
                points.push([1.02, j as f32 * 0.05 - 1.0 + 0.025, k as f32 * 0.05 + 0.025]);
            }
        }
        tree.insert_point_cloud(&points, [0.0, 0.0, 1.5], -1.0);
        tree
    }

    #[test]
    fn wall_is_occupied_floor_is_free_and_files_are_map_server_files() {
        let floor = FloorFrame::new(Vec3::z(), 0.0, Vec3::x(), "given", 0);
        let options = GridOptions {
            robot_radius: 0.0,
            ..GridOptions::default()
        };
        let grid = OccupancyGrid::from_octree(&room(), floor, &options);
        let at = |x: f64, y: f64| grid.cells[grid.cell_at(x, y).unwrap()];
        assert_eq!(at(1.02, 0.3), OCCUPIED);
        assert_eq!(at(0.0, 0.0), FREE);
        assert_eq!(at(-0.9, 0.9), FREE);
        let dilated = OccupancyGrid::from_octree(
            &room(),
            floor,
            &GridOptions {
                robot_radius: 0.1,
                ..options
            },
        );
        assert_eq!(dilated.cells[dilated.cell_at(0.92, 0.3).unwrap()], OCCUPIED);
        assert_eq!(dilated.cells[dilated.cell_at(0.8, 0.3).unwrap()], FREE);
        let dir = tempfile::tempdir().unwrap();
        grid.write_map_server(dir.path(), "grid").unwrap();
        let (w, h, data) = read_pgm(&dir.path().join("grid.pgm")).unwrap();
        assert_eq!((w, h), (grid.width, grid.height));
        assert_eq!(data[..w], grid.cells[(h - 1) * w..]);
        assert!(data.iter().all(|v| [OCCUPIED, FREE, UNKNOWN].contains(v)));
        let yaml = std::fs::read_to_string(dir.path().join("grid.yaml")).unwrap();
        assert!(
            yaml.starts_with("image: grid.pgm\nmode: trinary\nresolution: 0.05\norigin: ["),
            "{yaml}"
        );
        assert!(yaml.contains("negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"));
    }

    #[test]
    fn isolated_cells_are_speckles() {
        let floor = FloorFrame::new(Vec3::z(), 0.0, Vec3::x(), "given", 0);
        let mut grid = OccupancyGrid {
            width: 5,
            height: 5,
            resolution: 0.05,
            origin: [0.0, 0.0],
            cells: vec![FREE; 25],
            floor,
            speckles_removed: 0,
        };
        grid.cells[6] = OCCUPIED;
        for c in [18, 19, 23, 24] {
            grid.cells[c] = OCCUPIED;
        }
        assert_eq!(grid.remove_speckles(3), 1);
        assert_eq!(grid.count(OCCUPIED), 4);
    }
}
