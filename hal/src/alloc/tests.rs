use super::*;

#[global_allocator]
static GLOBAL: HaloAlloc = HaloAlloc;

/// Address of a fresh allocation, freed before returning.
fn addr_of<T>(v: T, p: impl Fn(&T) -> usize) -> usize {
    p(&v)
}

fn range(a: &FrameArena) -> std::ops::Range<usize> {
    let s = &SLOTS[a.slot];
    s.start.load(Ordering::Relaxed)..s.end.load(Ordering::Relaxed)
}

#[test]
fn scoped_allocations_come_from_the_arena_and_rewind_when_freed() {
    let mut a = FrameArena::new(1 << 16).unwrap();
    let r = range(&a);
    let first = a.scope(|| addr_of(Vec::<u64>::with_capacity(100), |v| v.as_ptr() as usize));
    assert!(r.contains(&first));
    assert_eq!(first % 8, 0);
    // Freed inside the scope: the next scope starts from the beginning again.
    let again = a.scope(|| addr_of(Vec::<u64>::with_capacity(100), |v| v.as_ptr() as usize));
    assert_eq!(first, again);
    let outside: Vec<u64> = Vec::with_capacity(100);
    assert!(!r.contains(&(outside.as_ptr() as usize)));
}

#[test]
fn memory_that_escapes_a_scope_stays_valid_until_freed() {
    let mut a = FrameArena::new(1 << 16).unwrap();
    let kept = a.scope(|| "escaped".repeat(10));
    assert!(range(&a).contains(&(kept.as_ptr() as usize)));
    // Still live: the next scope must not rewind over it.
    let next = a.scope(|| {
        let s = "x".repeat(200);
        s.as_ptr() as usize
    });
    assert!(next > kept.as_ptr() as usize);
    assert_eq!(kept, "escaped".repeat(10));
    let first = kept.as_ptr() as usize;
    drop(kept);
    let after = a.scope(|| addr_of("y".repeat(70), |s| s.as_ptr() as usize));
    assert_eq!(after, first, "rewound once nothing was live");
}

#[test]
fn a_full_arena_falls_back_to_the_system_and_growth_copies() {
    let mut a = FrameArena::new(256).unwrap();
    let r = range(&a);
    a.scope(|| {
        let big = vec![7u8; 4096];
        assert!(!r.contains(&(big.as_ptr() as usize)));
        assert!(big.iter().all(|&b| b == 7));
        let mut v: Vec<u32> = Vec::with_capacity(4);
        v.extend([1, 2, 3, 4]);
        assert!(r.contains(&(v.as_ptr() as usize)));
        // Grows past the arena: realloc moves it out, contents intact.
        v.extend(0..1000);
        assert_eq!(&v[..5], &[1, 2, 3, 4, 0]);
        assert_eq!(v.len(), 1004);
    });
}

#[test]
fn frees_from_another_thread_are_recognised() {
    let mut a = FrameArena::new(1 << 12).unwrap();
    let v = a.scope(|| vec![1u8; 100]);
    let p = v.as_ptr() as usize;
    std::thread::spawn(move || drop(v)).join().unwrap();
    let again = a.scope(|| addr_of(vec![2u8; 100], |v| v.as_ptr() as usize));
    assert_eq!(again, p);
}

#[test]
fn dropping_an_arena_with_live_memory_keeps_that_memory() {
    let mut a = FrameArena::new(1 << 12).unwrap();
    let v = a.scope(|| vec![9u8; 64]);
    drop(a);
    assert!(v.iter().all(|&b| b == 9));
    drop(v); // recognised by address, not handed to the system allocator
}

#[test]
fn each_thread_counts_its_own_system_allocations() {
    std::thread::spawn(|| {
        let before = thread_system_allocs();
        let v: Vec<u8> = Vec::with_capacity(1000);
        assert_eq!(thread_system_allocs(), before + 1);
        let mut a = FrameArena::new(1 << 12).unwrap();
        let n = thread_system_allocs();
        a.scope(|| drop(std::hint::black_box(vec![1u8; 100])));
        assert_eq!(thread_system_allocs(), n, "arena allocations are not heap");
        drop(v);
    })
    .join()
    .unwrap();
}
