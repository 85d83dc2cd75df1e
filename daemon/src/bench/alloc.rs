//! Heap allocations for `halo bench`'s allocations per frame, from the
//! counters of the `halo` binary's global allocator (halo_hal::alloc): calls
//! that reached the system allocator; frame-arena allocations are not heap.

use halo_hal::alloc::stats;

/// Heap allocations so far, or `None` when [`halo_hal::alloc::HaloAlloc`] is
/// not the global allocator of this process (a library test binary, say).
pub fn allocations() -> Option<u64> {
    let before = stats().system;
    let probe = std::hint::black_box(Box::new(0u64));
    let after = stats().system;
    drop(probe);
    (after > before).then_some(before)
}
