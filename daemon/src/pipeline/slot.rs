//! Newest-wins hand-off of panoramas from the stitch stage to the perception
//! stage: three preallocated buffers swapped under a mutex, never copied.

use std::sync::{Condvar, Mutex, PoisonError};
use std::time::Duration;

/// One stitched frame set.
#[derive(Debug)]
pub struct PanoFrame {
    pub seq: u64,
    /// Capture time of the frame set (clock ns).
    pub stamp_ns: u64,
    /// When the stitcher had the whole set, and when the panorama was done (clock ns).
    pub assembled_ns: u64,
    pub stitched_ns: u64,
    pub rgb: Vec<u8>,
    pub mask: Vec<u8>,
    pub cameras_ok: heapless::Vec<bool, 8>,
}

impl PanoFrame {
    pub(super) fn new(width: u32, height: u32) -> Self {
        let px = width as usize * height as usize;
        Self {
            seq: 0,
            stamp_ns: 0,
            assembled_ns: 0,
            stitched_ns: 0,
            rgb: vec![0; px * 3],
            mask: vec![0; px],
            cameras_ok: heapless::Vec::new(),
        }
    }
}

#[derive(Debug)]
struct Inner {
    ready: Option<PanoFrame>,
    spare: heapless::Vec<PanoFrame, 3>,
    /// Frames replaced before the reader took them.
    dropped: u64,
}

/// The slot between two stages.
#[derive(Debug)]
pub struct PanoSlot {
    inner: Mutex<Inner>,
    cv: Condvar,
}

impl PanoSlot {
    pub fn new(width: u32, height: u32) -> Self {
        let mut spare = heapless::Vec::new();
        for _ in 0..3 {
            let _ = spare.push(PanoFrame::new(width, height));
        }
        Self {
            inner: Mutex::new(Inner {
                ready: None,
                spare,
                dropped: 0,
            }),
            cv: Condvar::new(),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        // A panicking holder leaves plain buffers behind: still usable.
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// A buffer to fill (the oldest unread frame if the reader is behind).
    pub fn take_spare(&self) -> Option<PanoFrame> {
        let mut g = self.lock();
        if let Some(f) = g.spare.pop() {
            return Some(f);
        }
        let f = g.ready.take();
        if f.is_some() {
            g.dropped += 1;
        }
        f
    }

    /// Publish a filled frame; an unread older one goes back to the spares.
    pub fn publish(&self, frame: PanoFrame) {
        let mut g = self.lock();
        if let Some(old) = g.ready.replace(frame) {
            g.dropped += 1;
            let _ = g.spare.push(old);
        }
        drop(g);
        self.cv.notify_one();
    }

    /// Return a buffer without publishing it (stitch failed).
    pub fn give_back(&self, frame: PanoFrame) {
        let _ = self.lock().spare.push(frame);
    }

    /// The newest frame, waiting up to `timeout`.
    pub fn wait(&self, timeout: Duration) -> Option<PanoFrame> {
        let g = self.lock();
        let (mut g, _) = self
            .cv
            .wait_timeout_while(g, timeout, |i| i.ready.is_none())
            .unwrap_or_else(PoisonError::into_inner);
        g.ready.take()
    }

    pub fn dropped(&self) -> u64 {
        self.lock().dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn newest_wins_and_buffers_circulate() {
        let slot = PanoSlot::new(4, 2);
        for seq in 1..=5 {
            let mut f = slot.take_spare().unwrap();
            f.seq = seq;
            slot.publish(f);
        }
        let f = slot.wait(Duration::from_millis(1)).unwrap();
        assert_eq!(f.seq, 5);
        assert_eq!(slot.dropped(), 4);
        assert!(slot.wait(Duration::from_millis(1)).is_none());
        slot.give_back(f);
        // Still three buffers in circulation.
        let a = slot.take_spare().unwrap();
        let b = slot.take_spare().unwrap();
        let c = slot.take_spare().unwrap();
        assert!(slot.take_spare().is_none());
        assert_eq!(a.rgb.len(), 24);
        drop((b, c));
    }
}
