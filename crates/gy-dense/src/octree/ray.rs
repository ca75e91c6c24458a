//! Ray casting and scan insertion, as OctoMap's computeRayKeys (3D DDA of Amanatides & Woo,
//! with OctoMap's float/double mix so the same cells are visited) and insertPointCloud
//! (free cells along each ray, the end point occupied, occupied cells winning over free ones).

use super::OcTree;

/// Cell key per axis.
pub type Key = [u16; 3];
/// The cells a ray passes through, origin included, end cell excluded.
pub type KeyRay = Vec<Key>;

impl OcTree {
    /// Append the cells from `origin` to `end` (end cell excluded) to `ray`; `false` when
    /// either lies outside the tree.
    pub fn compute_ray_keys(&self, origin: [f32; 3], end: [f32; 3], ray: &mut KeyRay) -> bool {
        let (Some(key_origin), Some(key_end)) = (self.point_to_key(origin), self.point_to_key(end)) else {
            return false;
        };
        if key_origin == key_end {
            return true;
        }
        ray.push(key_origin);
        let d = [end[0] - origin[0], end[1] - origin[1], end[2] - origin[2]];
        let length = ((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) as f64).sqrt() as f32;
        let direction = d.map(|v| v / length);
        let mut step = [0i32; 3];
        let mut t_max = [f64::MAX; 3];
        let mut t_delta = [f64::MAX; 3];
        let mut current = key_origin;
        for i in 0..3 {
            step[i] = if direction[i] > 0.0 {
                1
            } else if direction[i] < 0.0 {
                -1
            } else {
                0
            };
            if step[i] != 0 {
                let mut border = self.key_to_coord(current[i]);
                border += (step[i] as f64 * self.resolution() * 0.5) as f32 as f64;
                t_max[i] = (border - origin[i] as f64) / direction[i] as f64;
                t_delta[i] = self.resolution() / (direction[i].abs() as f64);
            }
        }
        loop {
            let dim = if t_max[0] < t_max[1] {
                if t_max[0] < t_max[2] {
                    0
                } else {
                    2
                }
            } else if t_max[1] < t_max[2] {
                1
            } else {
                2
            };
            current[dim] = (current[dim] as i32 + step[dim]) as u16;
            t_max[dim] += t_delta[dim];
            if current == key_end {
                break;
            }
            // Past the ray's length without meeting the end cell: rounding, stop here.
            let travelled = t_max[0].min(t_max[1]).min(t_max[2]);
            if travelled > length as f64 {
                break;
            }
            ray.push(current);
        }
        true
    }

    /// The free and occupied cells of one scan from `origin` (OctoMap's computeUpdate):
    /// sorted, without duplicates, disjoint. `max_range` < 0 means unlimited; beyond it a ray
    /// only clears space up to `max_range`.
    pub fn scan_cells(&self, points: &[[f32; 3]], origin: [f32; 3], max_range: f64) -> (Vec<Key>, Vec<Key>) {
        let mut free = Vec::new();
        let mut occupied = Vec::new();
        for p in points {
            let d = [p[0] - origin[0], p[1] - origin[1], p[2] - origin[2]];
            let range = ((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) as f64).sqrt();
            if max_range < 0.0 || range <= max_range {
                self.compute_ray_keys(origin, *p, &mut free);
                if let Some(k) = self.point_to_key(*p) {
                    occupied.push(k);
                }
            } else {
                let n = (range as f32).max(f32::MIN_POSITIVE);
                let end = std::array::from_fn(|k| origin[k] + d[k] / n * max_range as f32);
                self.compute_ray_keys(origin, end, &mut free);
            }
        }
        // Sorted as packed integers: the same (lexicographic) order as the key arrays, and
        // several times faster to sort; the sort dominated a scan's cost.
        let (free, occupied) = (sorted_unique(&free), sorted_unique(&occupied));
        let free = free
            .into_iter()
            .filter(|k| occupied.binary_search(k).is_err())
            .map(unpack)
            .collect();
        (free, occupied.into_iter().map(unpack).collect())
    }

    /// Insert one scan (OctoMap's insertPointCloud without lazy evaluation): every free cell
    /// gets one miss, then every occupied cell one hit. The result does not depend on the
    /// order of the points.
    pub fn insert_point_cloud(&mut self, points: &[[f32; 3]], origin: [f32; 3], max_range: f64) {
        let (free, occupied) = self.scan_cells(points, origin, max_range);
        for k in free {
            self.update(k, false);
        }
        for k in occupied {
            self.update(k, true);
        }
    }
}

fn pack(k: &Key) -> u64 {
    ((k[0] as u64) << 32) | ((k[1] as u64) << 16) | k[2] as u64
}

fn unpack(v: u64) -> Key {
    [(v >> 32) as u16, (v >> 16) as u16, v as u16]
}

fn sorted_unique(keys: &[Key]) -> Vec<u64> {
    let mut packed: Vec<u64> = keys.iter().map(pack).collect();
    packed.sort_unstable();
    packed.dedup();
    packed
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_along_an_axis_visits_each_cell_once() {
        let t = OcTree::new(0.1);
        let mut ray = Vec::new();
        assert!(t.compute_ray_keys([0.05, 0.05, 0.05], [0.55, 0.05, 0.05], &mut ray));
        assert_eq!(ray.len(), 5);
        for (i, k) in ray.iter().enumerate() {
            assert_eq!(*k, [32768 + i as u16, 32768, 32768]);
        }
        ray.clear();
        assert!(t.compute_ray_keys([0.05; 3], [0.07; 3], &mut ray));
        assert!(ray.is_empty());
        assert!(!t.compute_ray_keys([0.0; 3], [1e6, 0.0, 0.0], &mut ray));
    }

    #[test]
    fn scan_marks_end_points_occupied_and_rays_free() {
        let mut t = OcTree::new(0.1);
        let wall: Vec<[f32; 3]> = (0..10).map(|i| [1.05, i as f32 * 0.1 - 0.45, 0.05]).collect();
        t.insert_point_cloud(&wall, [0.05, 0.05, 0.05], -1.0);
        let hit = t.point_to_key([1.05, 0.05, 0.05]).unwrap();
        let free = t.point_to_key([0.55, 0.05, 0.05]).unwrap();
        assert!(t.is_occupied_log_odds(t.log_odds_at(hit).unwrap()));
        assert!(!t.is_occupied_log_odds(t.log_odds_at(free).unwrap()));
        assert_eq!(t.log_odds_at(t.point_to_key([-2.0, 0.0, 0.0]).unwrap()), None);
        // Beyond max_range nothing is marked occupied.
        let mut short = OcTree::new(0.1);
        short.insert_point_cloud(&wall, [0.05, 0.05, 0.05], 0.5);
        assert_eq!(short.log_odds_at(hit), None);
    }
}
