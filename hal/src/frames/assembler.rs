//! Frame sets: the newest frame of each camera, grouped when their
//! timestamps lie within half a frame period. Pure and allocation-free after
//! construction; items are whatever the caller holds (shared-memory samples
//! in the daemon, so a set pins its frames until dropped).

/// Most cameras a set can hold.
pub const MAX_CAMERAS: usize = 8;

/// One member of an emitted set.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Member<T> {
    pub timestamp_ns: u64,
    pub item: T,
}

/// A set: one entry per camera, `None` for a camera counted as lost.
pub type Set<T> = heapless::Vec<Option<Member<T>>, MAX_CAMERAS>;

/// Counters of an assembler.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AssemblerStats {
    pub sets: u64,
    /// Sets emitted with at least one camera missing.
    pub partial_sets: u64,
    /// Frames replaced by a newer frame of the same camera before use.
    pub superseded: u64,
    /// Frames dropped because they were too old to match the others.
    pub unmatched: u64,
}

/// Groups frames into sets.
#[derive(Debug)]
pub struct FrameSetAssembler<T> {
    slots: heapless::Vec<Option<Member<T>>, MAX_CAMERAS>,
    last_seen: heapless::Vec<Option<u64>, MAX_CAMERAS>,
    window_ns: u64,
    lost_after_ns: u64,
    /// First frame time: a camera never seen is waited for from then on.
    started_ns: Option<u64>,
    stats: AssemblerStats,
}

/// Why an assembler cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AssemblerError {
    #[error("{0} cameras; an assembler holds 1 to {MAX_CAMERAS}")]
    Cameras(usize),
    #[error("fps {0} must be positive")]
    Fps(f64),
}

impl<T> FrameSetAssembler<T> {
    /// `cameras` cameras at `fps`; a camera with no frame within
    /// `lost_after_ns` of the newest frame is left out (`None`) of sets.
    pub fn new(cameras: usize, fps: f64, lost_after_ns: u64) -> Result<Self, AssemblerError> {
        if cameras == 0 || cameras > MAX_CAMERAS {
            return Err(AssemblerError::Cameras(cameras));
        }
        if !(fps.is_finite() && fps > 0.0) {
            return Err(AssemblerError::Fps(fps));
        }
        let mut slots = heapless::Vec::new();
        let mut last_seen = heapless::Vec::new();
        for _ in 0..cameras {
            let _ = slots.push(None);
            let _ = last_seen.push(None);
        }
        Ok(Self {
            slots,
            last_seen,
            window_ns: (1e9 / (2.0 * fps)) as u64,
            lost_after_ns,
            started_ns: None,
            stats: AssemblerStats::default(),
        })
    }

    /// Half a frame period: the widest timestamp spread within a set.
    pub fn window_ns(&self) -> u64 {
        self.window_ns
    }

    pub fn stats(&self) -> AssemblerStats {
        self.stats
    }

    /// Offers a frame; a frame it replaces is returned (and counted). A frame
    /// of an unknown camera is handed back untouched.
    pub fn push(&mut self, camera: usize, timestamp_ns: u64, item: T) -> Option<T> {
        let Some(slot) = self.slots.get_mut(camera) else {
            return Some(item);
        };
        self.started_ns.get_or_insert(timestamp_ns);
        if let Some(seen) = self.last_seen.get_mut(camera) {
            *seen = Some(seen.map_or(timestamp_ns, |s: u64| s.max(timestamp_ns)));
        }
        let old = slot.replace(Member { timestamp_ns, item });
        old.map(|m| {
            self.stats.superseded += 1;
            m.item
        })
    }

    /// A set, when one is ready: every camera within the window, or every
    /// camera not lost. Frames too old to match are dropped.
    pub fn take(&mut self) -> Option<Set<T>> {
        let newest = self.slots.iter().flatten().map(|m| m.timestamp_ns).max()?;
        let floor = newest.saturating_sub(self.window_ns);
        for slot in &mut self.slots {
            if slot.as_ref().is_some_and(|m| m.timestamp_ns < floor) {
                *slot = None;
                self.stats.unmatched += 1;
            }
        }
        let lost_floor = newest.saturating_sub(self.lost_after_ns);
        let mut missing = 0;
        for (slot, seen) in self.slots.iter().zip(&self.last_seen) {
            if slot.is_none() {
                // A camera still delivering will soon have a matching frame: wait.
                if seen.or(self.started_ns).is_some_and(|s| s >= lost_floor) {
                    return None;
                }
                missing += 1;
            }
        }
        if missing == self.slots.len() {
            return None;
        }
        let mut set = Set::new();
        for slot in &mut self.slots {
            let _ = set.push(slot.take());
        }
        self.stats.sets += 1;
        if missing > 0 {
            self.stats.partial_sets += 1;
        }
        Some(set)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn ids(set: &Set<u32>) -> Vec<Option<u32>> {
        set.iter().map(|m| m.as_ref().map(|m| m.item)).collect()
    }

    #[test]
    fn groups_frames_within_half_a_period() {
        let mut a = FrameSetAssembler::new(3, 30.0, 200 * MS).unwrap();
        assert_eq!(a.window_ns(), 16_666_666);
        a.push(0, 1000 * MS, 10);
        a.push(1, 1005 * MS, 11);
        assert!(a.take().is_none(), "camera 2 still expected");
        a.push(2, 1012 * MS, 12);
        assert_eq!(ids(&a.take().unwrap()), [Some(10), Some(11), Some(12)]);
        assert!(a.take().is_none());
        assert_eq!(a.stats().sets, 1);
    }

    #[test]
    fn newest_wins_and_stale_frames_are_dropped() {
        let mut a = FrameSetAssembler::new(2, 30.0, 200 * MS).unwrap();
        assert_eq!(a.push(0, 1000 * MS, 1), None);
        assert_eq!(a.push(0, 1033 * MS, 2), Some(1));
        // Camera 1's frame is 40 ms older than camera 0's newest: no match.
        a.push(1, 993 * MS, 3);
        assert!(a.take().is_none());
        assert_eq!(a.stats().unmatched, 1);
        a.push(1, 1030 * MS, 4);
        assert_eq!(ids(&a.take().unwrap()), [Some(2), Some(4)]);
        assert_eq!(a.stats().superseded, 1);
    }

    #[test]
    fn a_lost_camera_gives_partial_sets() {
        let mut a = FrameSetAssembler::new(2, 30.0, 100 * MS).unwrap();
        a.push(0, 1000 * MS, 1);
        a.push(1, 1000 * MS, 2);
        assert!(a.take().is_some());
        // Camera 1 stops; camera 0 goes on.
        a.push(0, 1050 * MS, 3);
        assert!(a.take().is_none(), "camera 1 seen 50 ms ago: wait");
        a.push(0, 1150 * MS, 4);
        assert_eq!(ids(&a.take().unwrap()), [Some(4), None]);
        assert_eq!(a.stats().partial_sets, 1);
    }

    #[test]
    fn bad_arguments_and_unknown_cameras() {
        // A camera that never delivers is waited for, then left out.
        let mut a = FrameSetAssembler::new(2, 30.0, 100 * MS).unwrap();
        a.push(0, 1000 * MS, 1u32);
        assert!(a.take().is_none());
        a.push(0, 1101 * MS, 2);
        assert_eq!(ids(&a.take().unwrap()), [Some(2), None]);
        assert!(FrameSetAssembler::<u8>::new(0, 30.0, 0).is_err());
        assert!(FrameSetAssembler::<u8>::new(9, 30.0, 0).is_err());
        assert!(FrameSetAssembler::<u8>::new(2, 0.0, 0).is_err());
        let mut a = FrameSetAssembler::new(1, 30.0, 0).unwrap();
        assert_eq!(a.push(5, 0, 7u8), Some(7));
    }
}
