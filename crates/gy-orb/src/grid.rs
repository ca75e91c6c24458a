//! A per-frame cell grid over keypoint positions for fast window queries, as ORB-SLAM's Frame
//! (`FRAME_GRID_COLS x FRAME_GRID_ROWS` = 64 x 48 cells over the undistorted image bounds).

pub const GRID_COLS: usize = 64;
pub const GRID_ROWS: usize = 48;

#[derive(Debug, Clone)]
pub struct FeatureGrid {
    min_x: f32,
    min_y: f32,
    inv_cell_w: f32,
    inv_cell_h: f32,
    cells: Vec<Vec<u32>>,
}

impl FeatureGrid {
    /// Build over `[min_x, max_x) x [min_y, max_y)`; points outside are not indexed (ORB-SLAM
    /// drops them too).
    pub fn new(points: &[(f32, f32)], min_x: f32, max_x: f32, min_y: f32, max_y: f32) -> Self {
        let inv_cell_w = GRID_COLS as f32 / (max_x - min_x).max(1e-6);
        let inv_cell_h = GRID_ROWS as f32 / (max_y - min_y).max(1e-6);
        let mut grid = FeatureGrid {
            min_x,
            min_y,
            inv_cell_w,
            inv_cell_h,
            cells: vec![Vec::new(); GRID_COLS * GRID_ROWS],
        };
        for (i, &(x, y)) in points.iter().enumerate() {
            // Cells are [k w, (k+1) w): floor, so that the last column keeps its points
            // (ORB-SLAM rounds and silently drops points of the last half cell).
            let cx = ((x - min_x) * inv_cell_w).floor();
            let cy = ((y - min_y) * inv_cell_h).floor();
            if cx >= 0.0 && cy >= 0.0 && (cx as usize) < GRID_COLS && (cy as usize) < GRID_ROWS {
                grid.cells[cy as usize * GRID_COLS + cx as usize].push(i as u32);
            }
        }
        grid
    }

    /// Indices of the points within the square window `|dx| < r, |dy| < r` around `(x, y)`, for
    /// which `keep(index)` holds (e.g. a level range). `points` is the slice the grid was built on.
    pub fn in_area(
        &self,
        points: &[(f32, f32)],
        x: f32,
        y: f32,
        r: f32,
        mut keep: impl FnMut(usize) -> bool,
    ) -> Vec<usize> {
        let mut out = Vec::new();
        let c0 = ((x - self.min_x - r) * self.inv_cell_w).floor().max(0.0) as usize;
        let c1 = ((x - self.min_x + r) * self.inv_cell_w).floor();
        let r0 = ((y - self.min_y - r) * self.inv_cell_h).floor().max(0.0) as usize;
        let r1 = ((y - self.min_y + r) * self.inv_cell_h).floor();
        if c1 < 0.0 || r1 < 0.0 || c0 >= GRID_COLS || r0 >= GRID_ROWS {
            return out;
        }
        let c1 = (c1 as usize).min(GRID_COLS - 1);
        let r1 = (r1 as usize).min(GRID_ROWS - 1);
        for row in r0..=r1 {
            for col in c0..=c1 {
                for &i in &self.cells[row * GRID_COLS + col] {
                    let (px, py) = points[i as usize];
                    if (px - x).abs() < r && (py - y).abs() < r && keep(i as usize) {
                        out.push(i as usize);
                    }
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn window_queries_equal_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut rnd = || rng.gen::<f32>();
        let pts: Vec<(f32, f32)> = (0..2000).map(|_| (rnd() * 640.0, rnd() * 480.0)).collect();
        let grid = FeatureGrid::new(&pts, 0.0, 640.0, 0.0, 480.0);
        for &(x, y, r) in &[
            (320.0, 240.0, 15.0),
            (0.0, 0.0, 40.0),
            (639.0, 479.0, 7.5),
            (100.0, 400.0, 100.0),
        ] {
            let mut got = grid.in_area(&pts, x, y, r, |_| true);
            got.sort();
            let want: Vec<usize> = (0..pts.len())
                .filter(|&i| (pts[i].0 - x).abs() < r && (pts[i].1 - y).abs() < r)
                .collect();
            assert_eq!(got, want, "({x},{y}) r={r}");
        }
    }
}
