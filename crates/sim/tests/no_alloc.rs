//! The step loop must not touch the heap: a counting allocator watches 100,000 steps.

use nearmiss_sim::bench::BenchWorld;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    // Only the test's own thread counts: the test harness allocates on its threads meanwhile.
    static WATCHING: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if WATCHING.with(|w| w.get()) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn stepping_does_not_allocate() {
    let mut straight = BenchWorld::halting_car(0.0);
    let mut weaving = BenchWorld::halting_car_weaving(0.0);
    WATCHING.with(|w| w.set(true));
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    let mut hits = 0;
    for _ in 0..100_000 {
        hits += straight.step() as u32 + weaving.step() as u32;
        let w = &weaving.world;
        hits += w.is_visible(weaving.ego, weaving.lead, None) as u32;
        hits += w.collision_exists(Some(weaving.ego)) as u32;
    }
    let after = ALLOCATIONS.load(Ordering::Relaxed);
    WATCHING.with(|w| w.set(false));
    assert_eq!(after - before, 0, "allocations in the step loop");
    assert!(hits > 0);
}
