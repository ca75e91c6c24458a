//! Where local mapping runs: in line, in the tracking thread (`--sequential`, bit-reproducible),
//! or in its own thread fed by a queue of keyframes (ORB-SLAM's Local Mapping thread).
//!
//! The map is shared behind one `RwLock`: tracking holds it while it tracks a frame, local
//! mapping while it processes a keyframe, except for the local bundle adjustment, which runs
//! on a copy of its window between two short locks. They alternate; local mapping's work lands in the
//! time the tracking thread waits for the next frame's features (decoded and extracted in the
//! pipeline's producer thread), so keyframe frames no longer pay for it.
//! Messages carry the map's epoch: keyframes queued for a map that tracking has since replaced
//! (lost, new map) are dropped instead of being applied to the wrong map.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::{channel, Sender};
use std::sync::{Arc, RwLock};
use std::thread::JoinHandle;

use crate::local_mapping::{LocalMapping, LocalMappingOptions};
use crate::map::{KeyFrameId, Map};
use crate::rig::Rig;

pub type SharedMap = Arc<RwLock<Map>>;

/// Counters of the local mapping work, for the run's statistics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MappingStats {
    pub keyframes_processed: usize,
    pub culled_points: usize,
    pub culled_keyframes: usize,
    pub triangulated: usize,
    pub fused: usize,
    pub ba_outliers: usize,
    /// Keyframes dropped because their map was replaced before they were processed.
    pub stale: usize,
    /// Keyframes processed while more waited, whose fusion, bundle adjustment and keyframe
    /// culling were left to the backlog's last keyframe (ORB-SLAM3's `CheckNewKeyFrames`).
    pub adjustments_deferred: usize,
}

impl MappingStats {
    fn add(&mut self, lm: &LocalMapping) {
        self.culled_points += lm.culled_points;
        self.culled_keyframes += lm.culled_keyframes;
        self.triangulated += lm.triangulated;
        self.fused += lm.fused;
        self.ba_outliers += lm.ba_outliers;
    }
}

enum Mode {
    Inline {
        current: LocalMapping,
        epoch: usize,
        stats: MappingStats,
    },
    Thread {
        queue: Option<Sender<(usize, KeyFrameId)>>,
        pending: Arc<AtomicUsize>,
        handle: Option<JoinHandle<MappingStats>>,
    },
}

pub struct Mapper {
    mode: Mode,
    options: LocalMappingOptions,
}

impl Mapper {
    pub fn inline(options: LocalMappingOptions) -> Mapper {
        Mapper {
            mode: Mode::Inline {
                current: LocalMapping::new(options),
                epoch: 0,
                stats: MappingStats::default(),
            },
            options,
        }
    }

    /// Start the local mapping thread on `map`.
    pub fn thread(options: LocalMappingOptions, map: SharedMap, rig: Rig) -> Mapper {
        let (tx, rx) = channel::<(usize, KeyFrameId)>();
        let pending = Arc::new(AtomicUsize::new(0));
        let left = Arc::clone(&pending);
        let handle = std::thread::Builder::new()
            .name("local-mapping".into())
            .spawn(move || {
                let mut stats = MappingStats::default();
                let mut current = LocalMapping::new(options);
                let mut epoch = usize::MAX;
                let lock = || map.write().unwrap_or_else(|poisoned| poisoned.into_inner());
                for (message_epoch, keyframe) in rx {
                    // `None`: the keyframe's map is gone; `Some(adjustment)`: its first half ran.
                    let (catching_up, started) = {
                        let mut map = lock();
                        // This keyframe is counted in `left` until it is done: more than one
                        // means a backlog, which ORB-SLAM3 works off without fusion and
                        // adjustment. Read under the lock, as late as it can be.
                        let catching_up = left.load(Ordering::Acquire) > 1;
                        if map.epoch != message_epoch {
                            stats.stale += 1;
                            (catching_up, None)
                        } else {
                            if epoch != message_epoch {
                                stats.add(&current);
                                current = LocalMapping::new(options);
                                epoch = message_epoch;
                            }
                            let adjustment = current.before_adjustment(&mut map, keyframe, &rig, catching_up);
                            (catching_up, Some(adjustment))
                        }
                    };
                    if let Some(mut adjustment) = started {
                        // Bundle adjustment runs on its own copy, without the lock: tracking
                        // goes on meanwhile (it took seconds on large windows).
                        if let Some(ba) = &mut adjustment {
                            ba.optimise(&rig);
                        }
                        let mut map = lock();
                        if map.epoch == message_epoch {
                            current.after_adjustment(&mut map, keyframe, adjustment, &rig, catching_up);
                            stats.keyframes_processed += 1;
                            stats.adjustments_deferred += usize::from(catching_up);
                        } else {
                            stats.stale += 1;
                        }
                    }
                    left.fetch_sub(1, Ordering::AcqRel);
                }
                stats.add(&current);
                stats
            })
            .expect("the local mapping thread starts");
        Mapper {
            mode: Mode::Thread {
                queue: Some(tx),
                pending,
                handle: Some(handle),
            },
            options,
        }
    }

    pub fn options(&self) -> LocalMappingOptions {
        self.options
    }

    /// Keyframes waiting for local mapping (always 0 in line).
    pub fn queued(&self) -> usize {
        match &self.mode {
            Mode::Inline { .. } => 0,
            Mode::Thread { pending, .. } => pending.load(Ordering::Acquire),
        }
    }

    /// Hand over a new keyframe of `map` (processed now in line, queued otherwise).
    pub fn keyframe(&mut self, map: &mut Map, keyframe: KeyFrameId, rig: &Rig) {
        match &mut self.mode {
            Mode::Inline { current, epoch, stats } => {
                if *epoch != map.epoch {
                    stats.add(current);
                    *current = LocalMapping::new(self.options);
                    *epoch = map.epoch;
                }
                current.process(map, keyframe, rig);
                stats.keyframes_processed += 1;
            }
            Mode::Thread { queue, pending, .. } => {
                if let Some(q) = queue {
                    pending.fetch_add(1, Ordering::AcqRel);
                    if q.send((map.epoch, keyframe)).is_err() {
                        pending.fetch_sub(1, Ordering::AcqRel);
                    }
                }
            }
        }
    }

    /// Let local mapping finish what is queued and stop; its counters.
    pub fn finish(&mut self) -> MappingStats {
        match &mut self.mode {
            Mode::Inline { current, stats, .. } => {
                let mut total = *stats;
                total.add(current);
                total
            }
            Mode::Thread { queue, handle, .. } => {
                queue.take();
                handle.take().map(|h| h.join().unwrap_or_default()).unwrap_or_default()
            }
        }
    }
}

impl Drop for Mapper {
    fn drop(&mut self) {
        // Never leave the thread behind (it exits when the queue closes).
        self.finish();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Keyframes that queue up while the map is locked are worked off as ORB-SLAM3 does: all
    /// but the last of the backlog without fusion, adjustment and keyframe culling.
    #[test]
    fn a_backlog_leaves_the_adjustment_to_its_last_keyframe() {
        let map: SharedMap = Arc::new(RwLock::new(Map::new(0)));
        let rig = crate::rig::test_rig();
        let mut mapper = Mapper::thread(LocalMappingOptions::default(), Arc::clone(&map), rig.clone());
        {
            // Tracking holds the map while three keyframes arrive.
            let mut guard = map.write().unwrap();
            for id in 0..3 {
                mapper.keyframe(&mut guard, KeyFrameId(id), &rig);
            }
            assert_eq!(mapper.queued(), 3);
        }
        let stats = mapper.finish();
        assert_eq!(stats.keyframes_processed, 3);
        assert_eq!(stats.adjustments_deferred, 2);
        assert_eq!(stats.stale, 0);
    }
}
