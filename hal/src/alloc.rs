//! Frame arenas: per-frame work that allocates inside third-party code (the
//! JPEG decoder's scratch buffers, iceoryx2's per-loan state) is served from
//! memory preallocated per stage instead of the heap, so the frame path makes
//! no heap calls in steady state (no allocator locks, no fragmentation).
//!
//! [`HaloAlloc`] is the process's global allocator (the `halo` binary installs
//! it). While a thread runs inside [`FrameArena::scope`], its allocations are
//! bump-allocated from that arena; everything else goes to the system
//! allocator. An arena is rewound only when every allocation made from it has
//! been freed, so memory that escapes a scope (an error message, a value
//! sent to another thread) stays valid: the arena then keeps bumping, and
//! falls back to the system allocator when full. Frees are recognised by
//! address from any thread. Counters say how often each path was taken.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};

/// Most arenas alive at once (one per capture stage and spare).
pub const MAX_ARENAS: usize = 32;

const NONE: usize = usize::MAX;

struct Slot {
    /// [start, end) of the arena's memory; 0..0 when the slot is free.
    start: AtomicUsize,
    end: AtomicUsize,
    /// Bump offset from `start` (only the owning thread moves it).
    next: AtomicUsize,
    /// Allocations from this arena not yet freed.
    live: AtomicUsize,
}

impl Slot {
    const fn new() -> Self {
        Self {
            start: AtomicUsize::new(0),
            end: AtomicUsize::new(0),
            next: AtomicUsize::new(0),
            live: AtomicUsize::new(0),
        }
    }

    fn contains(&self, p: usize) -> bool {
        let start = self.start.load(Ordering::Acquire);
        start != 0 && p >= start && p < self.end.load(Ordering::Acquire)
    }

    fn bump(&self, l: Layout) -> Option<*mut u8> {
        let start = self.start.load(Ordering::Relaxed);
        let end = self.end.load(Ordering::Relaxed);
        let at = start.checked_add(self.next.load(Ordering::Relaxed))?;
        let addr = at.checked_add(l.align() - 1)? & !(l.align() - 1);
        let stop = addr.checked_add(l.size().max(1))?;
        if stop > end {
            return None;
        }
        self.next.store(stop - start, Ordering::Relaxed);
        self.live.fetch_add(1, Ordering::AcqRel);
        Some(addr as *mut u8)
    }
}

static SLOTS: [Slot; MAX_ARENAS] = [const { Slot::new() }; MAX_ARENAS];
static SYSTEM_ALLOCS: AtomicU64 = AtomicU64::new(0);
static ARENA_ALLOCS: AtomicU64 = AtomicU64::new(0);
static ARENA_FALLBACKS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    // Const-initialised and without a destructor: safe to touch from inside
    // the allocator (no lazy registration, which would allocate).
    static ACTIVE: Cell<usize> = const { Cell::new(NONE) };
    static THREAD_SYSTEM: Cell<u64> = const { Cell::new(0) };
}

fn count_system() {
    SYSTEM_ALLOCS.fetch_add(1, Ordering::Relaxed);
    let _ = THREAD_SYSTEM.try_with(|c| c.set(c.get() + 1));
}

/// Calls this thread has made to the system allocator (alloc and realloc):
/// a stage compares it around its per-frame work.
pub fn thread_system_allocs() -> u64 {
    THREAD_SYSTEM.try_with(Cell::get).unwrap_or(0)
}

fn active() -> Option<&'static Slot> {
    let i = ACTIVE.try_with(Cell::get).unwrap_or(NONE);
    SLOTS.get(i)
}

fn owner(p: *mut u8) -> Option<&'static Slot> {
    let p = p as usize;
    SLOTS.iter().find(|s| s.contains(p))
}

/// Allocation counts since the process started.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AllocStats {
    /// Calls that reached the system allocator (alloc and realloc).
    pub system: u64,
    /// Allocations served by a frame arena.
    pub arena: u64,
    /// Allocations made in an arena scope that the arena could not serve.
    pub arena_fallbacks: u64,
}

pub fn stats() -> AllocStats {
    AllocStats {
        system: SYSTEM_ALLOCS.load(Ordering::Relaxed),
        arena: ARENA_ALLOCS.load(Ordering::Relaxed),
        arena_fallbacks: ARENA_FALLBACKS.load(Ordering::Relaxed),
    }
}

/// The global allocator: frame arenas in their scopes, the system elsewhere.
#[derive(Debug, Clone, Copy, Default)]
pub struct HaloAlloc;

// SAFETY: arena memory is handed out at most once until freed (the bump
// pointer only moves forward and rewinds when nothing is live), aligned as
// asked, and never passed to the system allocator; everything else is the
// system allocator's with its own contract.
unsafe impl GlobalAlloc for HaloAlloc {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if let Some(s) = active() {
            if let Some(p) = s.bump(l) {
                ARENA_ALLOCS.fetch_add(1, Ordering::Relaxed);
                return p;
            }
            ARENA_FALLBACKS.fetch_add(1, Ordering::Relaxed);
        }
        count_system();
        // SAFETY: same contract as ours.
        unsafe { System.alloc(l) }
    }

    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        if let Some(s) = owner(p) {
            s.live.fetch_sub(1, Ordering::AcqRel);
            return;
        }
        // SAFETY: not arena memory, so the system allocator's.
        unsafe { System.dealloc(p, l) }
    }

    unsafe fn realloc(&self, p: *mut u8, l: Layout, new_size: usize) -> *mut u8 {
        if owner(p).is_some() {
            // SAFETY: the caller guarantees a valid non-zero size for `l.align()`.
            let nl = unsafe { Layout::from_size_align_unchecked(new_size, l.align()) };
            // SAFETY: as for `alloc`.
            let q = unsafe { self.alloc(nl) };
            if !q.is_null() {
                // SAFETY: both blocks hold at least the smaller size and are distinct.
                unsafe { std::ptr::copy_nonoverlapping(p, q, l.size().min(new_size)) };
                // SAFETY: `p` came from us with layout `l`.
                unsafe { self.dealloc(p, l) };
            }
            return q;
        }
        count_system();
        // SAFETY: not arena memory, so the system allocator's.
        unsafe { System.realloc(p, l, new_size) }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ArenaError {
    #[error("all {MAX_ARENAS} frame-arena slots are in use")]
    NoSlot,
    #[error("cannot reserve {0} bytes for a frame arena")]
    OutOfMemory(usize),
}

/// One stage's arena. Work inside [`Self::scope`] allocates from it.
#[derive(Debug)]
pub struct FrameArena {
    slot: usize,
    buf: *mut u8,
    layout: Layout,
}

// SAFETY: the arena only hands its memory out inside `scope` on the calling
// thread; moving the handle between threads moves that right with it.
unsafe impl Send for FrameArena {}

const ALIGN: usize = 64;

impl FrameArena {
    /// Reserves `bytes` (rounded up to 64) from the system allocator.
    pub fn new(bytes: usize) -> Result<Self, ArenaError> {
        let size = bytes.max(ALIGN).next_multiple_of(ALIGN);
        let layout =
            Layout::from_size_align(size, ALIGN).map_err(|_| ArenaError::OutOfMemory(size))?;
        // SAFETY: non-zero size.
        let buf = unsafe { System.alloc(layout) };
        if buf.is_null() {
            return Err(ArenaError::OutOfMemory(size));
        }
        for (i, s) in SLOTS.iter().enumerate() {
            // Claim a free slot; `end` is set before `start` publishes it.
            if s.start.load(Ordering::Acquire) == 0 && s.end.load(Ordering::Acquire) == 0 {
                if s.end
                    .compare_exchange(0, buf as usize + size, Ordering::AcqRel, Ordering::Acquire)
                    .is_err()
                {
                    continue;
                }
                s.next.store(0, Ordering::Relaxed);
                s.live.store(0, Ordering::Relaxed);
                s.start.store(buf as usize, Ordering::Release);
                return Ok(Self {
                    slot: i,
                    buf,
                    layout,
                });
            }
        }
        // SAFETY: allocated above with `layout`, never handed out.
        unsafe { System.dealloc(buf, layout) };
        Err(ArenaError::NoSlot)
    }

    /// Runs `f` with this thread's allocations served from the arena.
    pub fn scope<R>(&mut self, f: impl FnOnce() -> R) -> R {
        let s = &SLOTS[self.slot];
        if s.live.load(Ordering::Acquire) == 0 {
            s.next.store(0, Ordering::Relaxed);
        }
        let prev = ACTIVE.try_with(|a| a.replace(self.slot)).unwrap_or(NONE);
        let r = f();
        let _ = ACTIVE.try_with(|a| a.set(prev));
        r
    }

    /// Bytes in use now (the bump offset).
    pub fn used(&self) -> usize {
        SLOTS[self.slot].next.load(Ordering::Relaxed)
    }

    pub fn capacity(&self) -> usize {
        self.layout.size()
    }
}

impl Drop for FrameArena {
    fn drop(&mut self) {
        let s = &SLOTS[self.slot];
        if s.live.load(Ordering::Acquire) != 0 {
            // Something allocated here is still alive: keep the memory and
            // the slot so its eventual free is still recognised.
            return;
        }
        s.start.store(0, Ordering::Release);
        s.end.store(0, Ordering::Release);
        // SAFETY: allocated in `new` with `layout`; nothing from it is live.
        unsafe { System.dealloc(self.buf, self.layout) };
    }
}

#[cfg(test)]
mod tests;
