//! Descriptor matching: Hamming distance on 256-bit descriptors, brute force with ratio test and
//! mutual check, windowed search around predicted positions (search by projection) with a
//! scale-level range, and ORB-SLAM's rotation-consistency histogram.

use crate::grid::FeatureGrid;
use crate::KeyPoint;

/// A 256-bit binary descriptor, byte 0 first (bit `i` of byte `b` is test `8b + i`).
pub type Descriptor = [u8; 32];

/// ORB-SLAM's thresholds: a match is good below TH_LOW, acceptable below TH_HIGH.
pub const TH_LOW: u32 = 50;
pub const TH_HIGH: u32 = 100;

/// Hamming distance (4 x u64 popcount).
#[inline]
pub fn hamming(a: &Descriptor, b: &Descriptor) -> u32 {
    let mut d = 0;
    for k in 0..4 {
        let x = u64::from_le_bytes(a[k * 8..k * 8 + 8].try_into().unwrap());
        let y = u64::from_le_bytes(b[k * 8..k * 8 + 8].try_into().unwrap());
        d += (x ^ y).count_ones();
    }
    d
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Match {
    pub query: usize,
    pub train: usize,
    pub distance: u32,
}

/// Best and second-best distance of `q` among `candidates` of `train`.
fn best_two(
    q: &Descriptor,
    train: &[Descriptor],
    candidates: impl Iterator<Item = usize>,
) -> Option<(usize, u32, u32)> {
    let mut best = (usize::MAX, u32::MAX);
    let mut second = u32::MAX;
    for j in candidates {
        let d = hamming(q, &train[j]);
        if d < best.1 {
            second = best.1;
            best = (j, d);
        } else if d < second {
            second = d;
        }
    }
    (best.0 != usize::MAX).then_some((best.0, best.1, second))
}

/// Brute-force matching: each query's nearest train descriptor, kept if its distance is at most
/// `max_distance`, below `ratio` x the second best (`ratio >= 1` disables the test) and, with
/// `mutual`, if the query is also the train descriptor's nearest.
pub fn match_brute_force(
    query: &[Descriptor],
    train: &[Descriptor],
    ratio: f32,
    mutual: bool,
    max_distance: u32,
) -> Vec<Match> {
    let nearest_query: Vec<usize> = if mutual {
        train
            .iter()
            .map(|t| best_two(t, query, 0..query.len()).map_or(usize::MAX, |b| b.0))
            .collect()
    } else {
        Vec::new()
    };
    let mut out = Vec::new();
    for (i, q) in query.iter().enumerate() {
        let Some((j, d, second)) = best_two(q, train, 0..train.len()) else {
            continue;
        };
        if d > max_distance {
            continue;
        }
        if ratio < 1.0 && second != u32::MAX && d as f32 >= ratio * second as f32 {
            continue;
        }
        if mutual && nearest_query[j] != i {
            continue;
        }
        out.push(Match {
            query: i,
            train: j,
            distance: d,
        });
    }
    out
}

/// ORB-SLAM's rotation-consistency check: histogram of the angle differences of the matches,
/// keep the matches in the three most populated bins (the second and third only if they hold at
/// least a tenth of the first). ORB-SLAM declares 30 bins but its `factor = 1/30` makes 12 bins
/// of 30 degrees; here `bins` bins cover 360 degrees as intended.
pub fn rotation_consistent(angle_diffs_deg: &[f32], bins: usize) -> Vec<bool> {
    let mut hist = vec![0usize; bins];
    let bin_of = |a: f32| {
        let mut r = a % 360.0;
        if r < 0.0 {
            r += 360.0;
        }
        ((r / 360.0 * bins as f32).round() as usize) % bins
    };
    for &a in angle_diffs_deg {
        hist[bin_of(a)] += 1;
    }
    let mut order: Vec<usize> = (0..bins).collect();
    order.sort_by_key(|&b| (std::cmp::Reverse(hist[b]), b));
    let max1 = hist[order[0]];
    let mut keep_bins = vec![false; bins];
    keep_bins[order[0]] = max1 > 0;
    for &b in order.iter().skip(1).take(2) {
        if hist[b] as f32 >= 0.1 * max1 as f32 && hist[b] > 0 {
            keep_bins[b] = true;
        }
    }
    angle_diffs_deg.iter().map(|&a| keep_bins[bin_of(a)]).collect()
}

/// One query of a search by projection: a descriptor expected near `(x, y)` at `level`.
#[derive(Debug, Clone, Copy)]
pub struct ProjectedQuery<'a> {
    pub descriptor: &'a Descriptor,
    pub x: f32,
    pub y: f32,
    pub radius: f32,
    pub min_level: u8,
    pub max_level: u8,
}

/// For each query, the best keypoint of the frame within its window and level range, if below
/// `max_distance` and (when `ratio < 1`) clearly better than the second best at the same level,
/// as ORB-SLAM's `SearchByProjection`. Each frame keypoint goes to its best query only.
pub fn search_by_projection(
    queries: &[ProjectedQuery],
    keypoints: &[KeyPoint],
    descriptors: &[Descriptor],
    positions: &[(f32, f32)],
    grid: &FeatureGrid,
    max_distance: u32,
    ratio: f32,
) -> Vec<Match> {
    let mut best_for_train: Vec<Option<Match>> = vec![None; keypoints.len()];
    for (qi, q) in queries.iter().enumerate() {
        let cands = grid.in_area(positions, q.x, q.y, q.radius, |j| {
            let l = keypoints[j].level;
            l >= q.min_level && l <= q.max_level
        });
        let mut best = (usize::MAX, u32::MAX, 0u8);
        let mut second = (u32::MAX, 0u8);
        for j in cands {
            let d = hamming(q.descriptor, &descriptors[j]);
            if d < best.1 {
                second = (best.1, best.2);
                best = (j, d, keypoints[j].level);
            } else if d < second.0 {
                second = (d, keypoints[j].level);
            }
        }
        if best.0 == usize::MAX || best.1 > max_distance {
            continue;
        }
        if ratio < 1.0 && best.2 == second.1 && second.0 != u32::MAX && best.1 as f32 > ratio * second.0 as f32 {
            continue;
        }
        let m = Match {
            query: qi,
            train: best.0,
            distance: best.1,
        };
        match best_for_train[best.0] {
            Some(prev) if prev.distance <= m.distance => {}
            _ => best_for_train[best.0] = Some(m),
        }
    }
    let mut out: Vec<Match> = best_for_train.into_iter().flatten().collect();
    out.sort_by_key(|m| m.query);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn desc(seed: u64) -> Descriptor {
        let mut s = seed.wrapping_mul(0x9E3779B97F4A7C15) | 1;
        std::array::from_fn(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s as u8
        })
    }

    fn flip(d: &Descriptor, bits: &[usize]) -> Descriptor {
        let mut o = *d;
        for &b in bits {
            o[b / 8] ^= 1 << (b % 8);
        }
        o
    }

    #[test]
    fn hamming_counts_differing_bits() {
        let a = desc(1);
        assert_eq!(hamming(&a, &a), 0);
        assert_eq!(hamming(&a, &flip(&a, &[0, 63, 64, 255])), 4);
        assert_eq!(hamming(&[0; 32], &[0xFF; 32]), 256);
    }

    #[test]
    fn brute_force_finds_perturbed_copies() {
        let train: Vec<Descriptor> = (0..200).map(desc).collect();
        let query: Vec<Descriptor> = (0..50).map(|i| flip(&train[i * 3], &[i, i + 40, 200])).collect();
        let m = match_brute_force(&query, &train, 0.8, true, TH_HIGH);
        assert_eq!(m.len(), 50);
        assert!(m.iter().all(|m| m.train == m.query * 3 && m.distance == 3));
    }

    #[test]
    fn rotation_histogram_keeps_the_dominant_rotation() {
        let mut diffs = vec![30.0f32; 40];
        diffs.extend([31.0, 32.5, 200.0, 95.0]);
        let keep = rotation_consistent(&diffs, 30);
        assert!(keep[..42].iter().all(|&k| k));
        assert!(
            !keep[42] && !keep[43],
            "outliers of single-count bins below 10% are dropped"
        );
    }
}

#[cfg(test)]
mod projection_tests {
    use super::*;
    use crate::KeyPoint;

    #[test]
    fn search_by_projection_finds_the_predicted_keypoint() {
        let kps: Vec<KeyPoint> = (0..100)
            .map(|i| KeyPoint {
                x: (i % 10) as f32 * 60.0 + 10.0,
                y: (i / 10) as f32 * 45.0 + 10.0,
                level: (i % 3) as u8,
                angle: 0.0,
                response: 1.0,
                size: 31.0,
            })
            .collect();
        let descs: Vec<Descriptor> = (0..100u64)
            .map(|i| std::array::from_fn(|b| (i.wrapping_mul(2654435761).rotate_left(b as u32) >> 3) as u8))
            .collect();
        let pos: Vec<(f32, f32)> = kps.iter().map(|k| (k.x, k.y)).collect();
        let grid = FeatureGrid::new(&pos, 0.0, 640.0, 0.0, 480.0);
        let target = 37;
        let q = [ProjectedQuery {
            descriptor: &descs[target],
            x: kps[target].x + 3.0,
            y: kps[target].y - 2.0,
            radius: 8.0,
            min_level: 0,
            max_level: 2,
        }];
        let m = search_by_projection(&q, &kps, &descs, &pos, &grid, TH_HIGH, 0.9);
        assert_eq!(
            m,
            vec![Match {
                query: 0,
                train: target,
                distance: 0
            }]
        );
        // Outside the level range or the window: nothing.
        let l = kps[target].level;
        let wrong_level = [ProjectedQuery {
            min_level: l + 1,
            max_level: l + 1,
            ..q[0]
        }];
        assert!(search_by_projection(&wrong_level, &kps, &descs, &pos, &grid, TH_HIGH, 0.9).is_empty());
        let far = [ProjectedQuery {
            x: kps[target].x + 20.0,
            ..q[0]
        }];
        assert!(search_by_projection(&far, &kps, &descs, &pos, &grid, TH_HIGH, 0.9)
            .iter()
            .all(|m| m.train != target));
    }
}
