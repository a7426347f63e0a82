//! The simulation step allocates nothing: counted with a wrapping global allocator.

// A global allocator needs `unsafe impl`; it only forwards to the system allocator.
#![allow(unsafe_code)]

mod common;

use sandvib_model::{Plant, Simulator, Surface};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn fifteen_seconds_without_allocating() {
    let p = common::ev();
    let plant = Plant::new(&p);
    let surface = Surface::flat();
    let sim = Simulator::new(&plant, &surface, 5e-4).unwrap();
    let x0 = plant.initial_state(80.0, 8.8, 3.0, 220.0, 0.0);
    let mut sum = 0.0;
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    sim.run(&|_t: f64| 220.0, x0, 0.0, 1e-3, 15_001, |_, x, a| {
        sum += x[0] + a.a_body
    })
    .unwrap();
    let after = ALLOCATIONS.load(Ordering::Relaxed);
    assert!(sum.is_finite());
    assert_eq!(after - before, 0, "allocations during 30 000 steps");
}
