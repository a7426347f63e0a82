//! The simulation step allocates nothing: counted with a wrapping global allocator.

// A global allocator needs `unsafe impl`; it only forwards to the system allocator.
#![allow(unsafe_code)]

mod common;

use sandvib_model::{Plant, Simulator, Surface};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

// Counted per thread: the test harness's own threads may allocate while the simulation
// runs (a CI run once saw 4 such allocations), and only the simulating thread is under test.
// A const-initialized `Cell` needs no allocation and no destructor.
thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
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
    let before = allocations();
    sim.run(&|_t: f64| 220.0, x0, 0.0, 1e-3, 15_001, |_, x, a| {
        sum += x[0] + a.a_body
    })
    .unwrap();
    let after = allocations();
    assert!(sum.is_finite());
    assert_eq!(after - before, 0, "allocations during 30 000 steps");
}
