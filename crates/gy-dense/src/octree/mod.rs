//! An occupancy octree with OctoMap's model and OctoMap's exact update rules, so that a tree
//! built here from the same scans is node for node the tree OctoMap 1.9 builds (and its `.bt`
//! file byte for byte the file OctoMap writes; see `bt.rs` and the reference test).
//!
//! - keys: `floor(coord / resolution) + 32768` per axis, 16 levels, leaves at depth 16;
//! - log-odds in f32: hit logodds(0.7), miss logodds(0.4), clamped to [logodds(0.1192),
//!   logodds(0.971)], occupied when >= logodds(0.5) = 0;
//! - an update walks from the root, expanding pruned nodes and creating missing children,
//!   then on the way back prunes each node whose eight children are equal leaves, otherwise
//!   sets it to the maximum of its children (OctoMap's conservative inner value);
//! - updates of a leaf already at the clamp bound are skipped (OctoMap's early abort).
//!
//! Nodes live in an arena (`Vec`) with children in blocks of eight indices rather than in
//! boxed pointers: fewer allocations and better locality, the same tree.

mod bt;
mod ray;

pub use bt::{parse_bt, read_bt};
pub use ray::{Key, KeyRay};

/// The tree depth (OctoMap's fixed 16 levels).
pub const TREE_DEPTH: u32 = 16;
/// Key of coordinate 0 (OctoMap's tree_max_val).
pub const TREE_MAX_VAL: i32 = 32768;
const NONE: u32 = u32::MAX;

/// OctoMap's `logodds(p)`: computed in f64, stored as f32.
pub fn logodds(p: f64) -> f32 {
    (p / (1.0 - p)).ln() as f32
}

/// The sensor model and thresholds, as probabilities (OctoMap's defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OccupancyModel {
    pub prob_hit: f64,
    pub prob_miss: f64,
    pub clamping_min: f64,
    pub clamping_max: f64,
    pub occupancy_threshold: f64,
}

impl Default for OccupancyModel {
    fn default() -> Self {
        OccupancyModel {
            prob_hit: 0.7,
            prob_miss: 0.4,
            clamping_min: 0.1192,
            clamping_max: 0.971,
            occupancy_threshold: 0.5,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct LogOddsModel {
    hit: f32,
    miss: f32,
    min: f32,
    max: f32,
    occupied: f32,
}

impl From<OccupancyModel> for LogOddsModel {
    fn from(m: OccupancyModel) -> Self {
        LogOddsModel {
            hit: logodds(m.prob_hit),
            miss: logodds(m.prob_miss),
            min: logodds(m.clamping_min),
            max: logodds(m.clamping_max),
            occupied: logodds(m.occupancy_threshold),
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Node {
    log_odds: f32,
    /// Index of this node's block of eight child slots, or NONE for a leaf.
    children: u32,
}

/// A leaf of the tree: its centre, depth (16 = one resolution cell) and log-odds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leaf {
    pub center: [f64; 3],
    pub depth: u32,
    /// The first (lowest) key of the cube the leaf covers.
    pub key: Key,
    pub log_odds: f32,
}

impl Leaf {
    /// Cells of the finest resolution along one side of this leaf.
    pub fn cells(&self) -> u32 {
        1 << (TREE_DEPTH - self.depth)
    }
}

#[derive(Debug, Clone)]
pub struct OcTree {
    resolution: f64,
    resolution_factor: f64,
    model: OccupancyModel,
    log: LogOddsModel,
    nodes: Vec<Node>,
    blocks: Vec<[u32; 8]>,
    free_nodes: Vec<u32>,
    free_blocks: Vec<u32>,
    root: u32,
    size: usize,
}

impl OcTree {
    pub fn new(resolution: f64) -> OcTree {
        OcTree::with_model(resolution, OccupancyModel::default())
    }

    pub fn with_model(resolution: f64, model: OccupancyModel) -> OcTree {
        OcTree {
            resolution,
            resolution_factor: 1.0 / resolution,
            model,
            log: model.into(),
            nodes: Vec::new(),
            blocks: Vec::new(),
            free_nodes: Vec::new(),
            free_blocks: Vec::new(),
            root: NONE,
            size: 0,
        }
    }

    pub fn resolution(&self) -> f64 {
        self.resolution
    }

    pub fn model(&self) -> OccupancyModel {
        self.model
    }

    /// Number of nodes (OctoMap's `size()`, the `.bt` header's `size`).
    pub fn size(&self) -> usize {
        self.size
    }

    pub fn is_empty(&self) -> bool {
        self.root == NONE
    }

    /// The log-odds bounds (min, max) of the clamping policy.
    pub fn clamping_log_odds(&self) -> (f32, f32) {
        (self.log.min, self.log.max)
    }

    pub fn is_occupied_log_odds(&self, log_odds: f32) -> bool {
        log_odds >= self.log.occupied
    }

    /// Key of one coordinate, or `None` outside the tree's ±32768-cell range.
    pub fn coord_to_key_checked(&self, coordinate: f64) -> Option<u16> {
        let scaled = (self.resolution_factor * coordinate).floor() as i64 + TREE_MAX_VAL as i64;
        (0..2 * TREE_MAX_VAL as i64).contains(&scaled).then_some(scaled as u16)
    }

    pub fn point_to_key(&self, p: [f32; 3]) -> Option<Key> {
        Some([
            self.coord_to_key_checked(p[0] as f64)?,
            self.coord_to_key_checked(p[1] as f64)?,
            self.coord_to_key_checked(p[2] as f64)?,
        ])
    }

    /// Centre coordinate of a finest-level key.
    pub fn key_to_coord(&self, key: u16) -> f64 {
        ((key as i32 - TREE_MAX_VAL) as f64 + 0.5) * self.resolution
    }

    fn alloc_node(&mut self, log_odds: f32) -> u32 {
        let node = Node {
            log_odds,
            children: NONE,
        };
        match self.free_nodes.pop() {
            Some(i) => {
                self.nodes[i as usize] = node;
                i
            }
            None => {
                self.nodes.push(node);
                (self.nodes.len() - 1) as u32
            }
        }
    }

    fn alloc_block(&mut self) -> u32 {
        match self.free_blocks.pop() {
            Some(b) => {
                self.blocks[b as usize] = [NONE; 8];
                b
            }
            None => {
                self.blocks.push([NONE; 8]);
                (self.blocks.len() - 1) as u32
            }
        }
    }

    fn child(&self, node: u32, pos: usize) -> Option<u32> {
        let b = self.nodes[node as usize].children;
        if b == NONE {
            return None;
        }
        let c = self.blocks[b as usize][pos];
        (c != NONE).then_some(c)
    }

    fn has_children(&self, node: u32) -> bool {
        self.nodes[node as usize].children != NONE
    }

    fn create_child(&mut self, node: u32, pos: usize) -> u32 {
        if self.nodes[node as usize].children == NONE {
            let b = self.alloc_block();
            self.nodes[node as usize].children = b;
        }
        let c = self.alloc_node(0.0);
        let b = self.nodes[node as usize].children;
        self.blocks[b as usize][pos] = c;
        self.size += 1;
        c
    }

    /// Give a pruned node eight children with its own value.
    fn expand(&mut self, node: u32) {
        let value = self.nodes[node as usize].log_odds;
        let b = self.alloc_block();
        for pos in 0..8 {
            let c = self.alloc_node(value);
            self.blocks[b as usize][pos] = c;
        }
        self.nodes[node as usize].children = b;
        self.size += 8;
    }

    fn collapsible(&self, node: u32) -> bool {
        let b = self.nodes[node as usize].children;
        if b == NONE {
            return false;
        }
        let block = self.blocks[b as usize];
        if block.contains(&NONE) {
            return false;
        }
        let first = self.nodes[block[0] as usize];
        block.iter().all(|&c| {
            let n = self.nodes[c as usize];
            n.children == NONE && n.log_odds == first.log_odds
        })
    }

    /// Replace eight equal leaf children by their parent (OctoMap's pruneNode).
    fn prune_node(&mut self, node: u32) -> bool {
        if !self.collapsible(node) {
            return false;
        }
        let b = self.nodes[node as usize].children;
        let block = self.blocks[b as usize];
        self.nodes[node as usize].log_odds = self.nodes[block[0] as usize].log_odds;
        self.nodes[node as usize].children = NONE;
        self.free_nodes.extend_from_slice(&block);
        self.free_blocks.push(b);
        self.size -= 8;
        true
    }

    fn max_child_log_odds(&self, node: u32) -> f32 {
        let b = self.nodes[node as usize].children;
        let mut m = -f32::MAX;
        if b != NONE {
            for &c in &self.blocks[b as usize] {
                if c != NONE {
                    m = m.max(self.nodes[c as usize].log_odds);
                }
            }
        }
        m
    }

    /// The deepest node on `key`'s path when it is a leaf (possibly a pruned inner cube),
    /// as OctoMap's search.
    fn search(&self, key: Key) -> Option<u32> {
        if self.root == NONE {
            return None;
        }
        let mut node = self.root;
        for depth in 0..TREE_DEPTH {
            let pos = child_index(key, TREE_DEPTH - 1 - depth);
            match self.child(node, pos) {
                Some(c) => node = c,
                None if !self.has_children(node) => return Some(node),
                None => return None,
            }
        }
        Some(node)
    }

    /// The log-odds of the cell at `key`, or `None` where the tree knows nothing.
    pub fn log_odds_at(&self, key: Key) -> Option<f32> {
        self.search(key).map(|n| self.nodes[n as usize].log_odds)
    }

    /// Integrate one hit (`occupied`) or miss at `key` (OctoMap's updateNode).
    pub fn update(&mut self, key: Key, occupied: bool) {
        let update = if occupied { self.log.hit } else { self.log.miss };
        if let Some(leaf) = self.search(key) {
            let v = self.nodes[leaf as usize].log_odds;
            if (update >= 0.0 && v >= self.log.max) || (update <= 0.0 && v <= self.log.min) {
                return;
            }
        }
        let mut just_created = false;
        if self.root == NONE {
            self.root = self.alloc_node(0.0);
            self.size += 1;
            just_created = true;
        }
        let mut path = [NONE; TREE_DEPTH as usize + 1];
        path[0] = self.root;
        let mut node = self.root;
        for depth in 0..TREE_DEPTH {
            let pos = child_index(key, TREE_DEPTH - 1 - depth);
            let created = match self.child(node, pos) {
                Some(_) => false,
                None if !self.has_children(node) && !just_created => {
                    self.expand(node);
                    false
                }
                None => {
                    self.create_child(node, pos);
                    true
                }
            };
            node = self.child(node, pos).expect("the child was just made");
            just_created = created;
            path[depth as usize + 1] = node;
        }
        let leaf = &mut self.nodes[node as usize];
        leaf.log_odds += update;
        if leaf.log_odds < self.log.min {
            leaf.log_odds = self.log.min;
        } else if leaf.log_odds > self.log.max {
            leaf.log_odds = self.log.max;
        }
        for depth in (0..TREE_DEPTH as usize).rev() {
            let n = path[depth];
            if !self.prune_node(n) {
                self.nodes[n as usize].log_odds = self.max_child_log_odds(n);
            }
        }
    }

    /// Set every node to the clamping bound on its side of the occupancy threshold.
    pub fn to_max_likelihood(&mut self) {
        if self.root == NONE {
            return;
        }
        let mut stack = vec![self.root];
        while let Some(n) = stack.pop() {
            let v = self.nodes[n as usize].log_odds;
            self.nodes[n as usize].log_odds = if v >= self.log.occupied {
                self.log.max
            } else {
                self.log.min
            };
            let b = self.nodes[n as usize].children;
            if b != NONE {
                stack.extend(self.blocks[b as usize].iter().copied().filter(|&c| c != NONE));
            }
        }
    }

    /// OctoMap's prune(): level by level from the deepest inner level up, stopping at the
    /// first level where nothing was pruned (as OctoMap does, for identical trees).
    pub fn prune(&mut self) {
        if self.root == NONE {
            return;
        }
        for max_depth in (1..TREE_DEPTH).rev() {
            if self.prune_level(self.root, 0, max_depth) == 0 {
                break;
            }
        }
    }

    fn prune_level(&mut self, node: u32, depth: u32, max_depth: u32) -> usize {
        if depth < max_depth {
            let mut pruned = 0;
            for pos in 0..8 {
                if let Some(c) = self.child(node, pos) {
                    pruned += self.prune_level(c, depth + 1, max_depth);
                }
            }
            pruned
        } else {
            self.prune_node(node) as usize
        }
    }

    /// Every leaf, in depth-first child order.
    pub fn leaves(&self) -> Vec<Leaf> {
        let mut out = Vec::new();
        if self.root == NONE {
            return out;
        }
        let mut stack = vec![(self.root, 0u32, [0u16; 3])];
        while let Some((n, depth, key)) = stack.pop() {
            let node = self.nodes[n as usize];
            if node.children == NONE {
                let half = if depth == TREE_DEPTH {
                    0.5
                } else {
                    (1u32 << (TREE_DEPTH - depth - 1)) as f64
                };
                let center = key.map(|k| ((k as i32 - TREE_MAX_VAL) as f64 + half) * self.resolution);
                let center = if depth == 0 { [0.0; 3] } else { center };
                out.push(Leaf {
                    center,
                    depth,
                    key,
                    log_odds: node.log_odds,
                });
                continue;
            }
            for pos in (0..8).rev() {
                if let Some(c) = self.child(n, pos) {
                    let bit = 1u16 << (TREE_DEPTH - 1 - depth);
                    let mut k = key;
                    for (axis, kk) in k.iter_mut().enumerate() {
                        if pos & (1 << axis) != 0 {
                            *kk |= bit;
                        }
                    }
                    stack.push((c, depth + 1, k));
                }
            }
        }
        out
    }

    // --- access for the .bt codec ---

    fn root(&self) -> Option<u32> {
        (self.root != NONE).then_some(self.root)
    }

    fn value(&self, node: u32) -> f32 {
        self.nodes[node as usize].log_odds
    }

    fn set_value(&mut self, node: u32, v: f32) {
        self.nodes[node as usize].log_odds = v;
    }

    fn new_root(&mut self) -> u32 {
        self.root = self.alloc_node(0.0);
        self.size = 1;
        self.root
    }
}

/// Which of a node's eight children holds `key` at bit `level` (x: 1, y: 2, z: 4).
fn child_index(key: Key, level: u32) -> usize {
    let bit = |k: u16| ((k >> level) & 1) as usize;
    bit(key[0]) | (bit(key[1]) << 1) | (bit(key[2]) << 2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn logodds_defaults_are_octomaps() {
        let t = OcTree::new(0.05);
        let (min, max) = t.clamping_log_odds();
        // OctoMap's comments round these to -2 and 3.5.
        assert!((min + 2.0).abs() < 1e-4 && (max - 3.5110).abs() < 1e-4, "{min} {max}");
        assert!((t.log.hit - 0.8473).abs() < 1e-4 && (t.log.miss + 0.4055).abs() < 1e-4);
    }

    #[test]
    fn updates_clamp_and_prune_to_one_cube() {
        let mut t = OcTree::new(0.1);
        let base = [TREE_MAX_VAL as u16; 3];
        // Eight cells of one depth-15 cube, hit until clamped: they prune into their parent.
        for _ in 0..10 {
            for pos in 0..8u16 {
                t.update(
                    [
                        base[0] + (pos & 1),
                        base[1] + ((pos >> 1) & 1),
                        base[2] + ((pos >> 2) & 1),
                    ],
                    true,
                );
            }
        }
        let leaves = t.leaves();
        assert_eq!(leaves.len(), 1);
        assert_eq!(leaves[0].depth, 15);
        assert_eq!(leaves[0].log_odds, t.log.max);
        assert_eq!(t.size(), 16);
        assert!((leaves[0].center[0] - 0.1).abs() < 1e-12);
        // A miss in the pruned cube expands it again.
        t.update(base, false);
        assert_eq!(t.size(), 24);
        assert_eq!(t.log_odds_at(base), Some(t.log.max + t.log.miss));
        assert_eq!(t.point_to_key([0.05, 0.05, 0.05]), Some(base));
        assert_eq!(t.coord_to_key_checked(-3277.0), None);
    }
}
