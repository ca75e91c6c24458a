//! ORB-SLAM's keypoint distribution (`DistributeOctTree`, a quadtree despite the name): split the
//! region into nodes until there are as many nodes as wanted features (or no node can be split),
//! splitting the most populated nodes first once the target is near, then keep the strongest
//! corner of each node. Ties are broken by creation order, so the result is deterministic.

/// A candidate: position relative to the region's origin and its response.
#[derive(Debug, Clone, Copy)]
pub struct Candidate {
    pub x: f32,
    pub y: f32,
    pub response: f32,
}

struct Node {
    ul: (i32, i32),
    br: (i32, i32),
    keys: Vec<u32>,
    /// Creation order, for deterministic tie-breaking.
    order: u32,
}

impl Node {
    fn divide(&self, cands: &[Candidate], next_order: &mut u32) -> [Node; 4] {
        let half_x = ((self.br.0 - self.ul.0) as f32 / 2.0).ceil() as i32;
        let half_y = ((self.br.1 - self.ul.1) as f32 / 2.0).ceil() as i32;
        let (mx, my) = (self.ul.0 + half_x, self.ul.1 + half_y);
        let mut make = |ul: (i32, i32), br: (i32, i32)| {
            *next_order += 1;
            Node {
                ul,
                br,
                keys: Vec::new(),
                order: *next_order,
            }
        };
        let mut n = [
            make(self.ul, (mx, my)),
            make((mx, self.ul.1), (self.br.0, my)),
            make((self.ul.0, my), (mx, self.br.1)),
            make((mx, my), self.br),
        ];
        for &k in &self.keys {
            let c = &cands[k as usize];
            let idx = match (c.x < mx as f32, c.y < my as f32) {
                (true, true) => 0,
                (false, true) => 1,
                (true, false) => 2,
                (false, false) => 3,
            };
            n[idx].keys.push(k);
        }
        n
    }
}

/// Indices of the kept candidates; `width x height` is the region size, `n` the wanted count.
pub fn distribute(cands: &[Candidate], width: i32, height: i32, n: usize) -> Vec<usize> {
    if cands.is_empty() || n == 0 {
        return Vec::new();
    }
    let n_ini = ((width as f32 / height.max(1) as f32).round() as i32).max(1);
    let hx = width as f32 / n_ini as f32;
    let mut order = 0u32;
    let mut nodes: Vec<Node> = (0..n_ini)
        .map(|i| {
            order += 1;
            Node {
                ul: ((hx * i as f32) as i32, 0),
                br: ((hx * (i + 1) as f32) as i32, height),
                keys: Vec::new(),
                order,
            }
        })
        .collect();
    for (k, c) in cands.iter().enumerate() {
        let i = ((c.x / hx) as usize).min(n_ini as usize - 1);
        nodes[i].keys.push(k as u32);
    }
    nodes.retain(|nd| !nd.keys.is_empty());

    loop {
        let prev = nodes.len();
        let mut next: Vec<Node> = Vec::with_capacity(nodes.len() * 4);
        let mut expandable = 0usize;
        for nd in nodes.drain(..) {
            if nd.keys.len() == 1 {
                next.push(nd);
                continue;
            }
            for child in nd.divide(cands, &mut order) {
                if !child.keys.is_empty() {
                    expandable += usize::from(child.keys.len() > 1);
                    next.push(child);
                }
            }
        }
        nodes = next;
        if nodes.len() >= n || nodes.len() == prev {
            break;
        }
        if nodes.len() + expandable * 3 > n {
            // Near the target: split the most populated nodes first, one at a time.
            loop {
                let prev = nodes.len();
                let mut order_of_split: Vec<usize> = (0..nodes.len()).filter(|&i| nodes[i].keys.len() > 1).collect();
                order_of_split.sort_by_key(|&i| (std::cmp::Reverse(nodes[i].keys.len()), nodes[i].order));
                let mut removed = vec![false; nodes.len()];
                let mut added: Vec<Node> = Vec::new();
                for &i in &order_of_split {
                    for child in nodes[i].divide(cands, &mut order) {
                        if !child.keys.is_empty() {
                            added.push(child);
                        }
                    }
                    removed[i] = true;
                    let count = nodes.len() - removed.iter().filter(|&&r| r).count() + added.len();
                    if count >= n {
                        break;
                    }
                }
                let mut kept: Vec<Node> = nodes
                    .drain(..)
                    .zip(removed)
                    .filter(|(_, r)| !r)
                    .map(|(nd, _)| nd)
                    .collect();
                kept.extend(added);
                nodes = kept;
                if nodes.len() >= n || nodes.len() == prev {
                    break;
                }
            }
            break;
        }
    }
    nodes
        .iter()
        .map(|nd| {
            let mut best = nd.keys[0];
            for &k in &nd.keys[1..] {
                if cands[k as usize].response > cands[best as usize].response {
                    best = k;
                }
            }
            best as usize
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tight_cluster_stops_splitting_as_in_orbslam() {
        // Splitting a node whose points all fall into one child adds no node, which ends the
        // distribution early (ORB-SLAM's `lNodes.size() == prevSize` rule).
        let mut c: Vec<Candidate> = (0..100)
            .map(|i| Candidate {
                x: (i % 10) as f32 * 0.5,
                y: (i / 10) as f32 * 0.5,
                response: i as f32,
            })
            .collect();
        c.push(Candidate {
            x: 600.0,
            y: 400.0,
            response: 0.0,
        });
        let kept = distribute(&c, 640, 480, 50);
        assert_eq!(kept.len(), 2);
        assert!(kept.contains(&99) && kept.contains(&100));
    }

    #[test]
    fn keeps_the_strongest_per_node_and_spreads_out() {
        // A dense cluster in one corner and a few points elsewhere: the quadtree must not spend
        // the whole budget on the cluster.
        let mut c = Vec::new();
        for i in 0..400 {
            c.push(Candidate {
                x: (i % 20) as f32 * 5.0,
                y: (i / 20) as f32 * 5.0,
                response: 100.0 + i as f32,
            });
        }
        for &(x, y) in &[(500.0, 20.0), (300.0, 300.0), (600.0, 400.0), (50.0, 400.0)] {
            c.push(Candidate { x, y, response: 1.0 });
        }
        let kept = distribute(&c, 640, 480, 20);
        assert!(kept.len() >= 20 && kept.len() <= 23, "{}", kept.len());
        for far in 400..404 {
            assert!(kept.contains(&far), "isolated point {far} kept");
        }
        // Fewer candidates than wanted: all are kept.
        assert_eq!(
            distribute(&c[400..], 640, 480, 50).len(),
            4,
            "spread candidates are all kept"
        );
        // As in ORB-SLAM, one split happens before the count is checked: up to 4 nodes survive.
        let strongest = distribute(&c[..400], 100, 100, 1);
        assert!(strongest.len() <= 4 && strongest.contains(&399), "{strongest:?}");
    }
}
