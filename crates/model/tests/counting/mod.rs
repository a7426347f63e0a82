//! A global allocator that counts the allocations of each thread, for the tests that prove
//! a hot loop allocates nothing (the simulation step here, the filter step in
//! `crates/ident/tests/alloc.rs`, which includes this file).
//!
//! Counted per thread: the test harness's own threads may allocate while the code under test
//! runs (a CI run once saw 4 such allocations), and only the thread under test counts.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

// A const-initialized `Cell` needs no allocation and no destructor.
thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

/// Allocations made by the current thread so far.
pub fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

// A global allocator needs `unsafe impl`; it only forwards to the system allocator.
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
