//! The simulation step allocates nothing: counted with a wrapping global allocator.

// A global allocator needs `unsafe impl`; it only forwards to the system allocator.
#![allow(unsafe_code)]

mod common;
mod counting;

use counting::allocations;
use sandvib_model::sim::Grid;
use sandvib_model::{Plant, Simulator, Surface};

#[test]
fn fifteen_seconds_without_allocating() {
    let p = common::ev();
    let plant = Plant::new(&p);
    let surface = Surface::flat();
    let sim = Simulator::new(&plant, &surface, 5e-4).unwrap();
    let x0 = plant.initial_state(80.0, 8.8, 3.0, 220.0, 0.0);
    let mut sum = 0.0;
    let before = allocations();
    sim.run(
        &|_t: f64| 220.0,
        x0,
        Grid {
            t0: 0.0,
            dt: 1e-3,
            n: 15_001,
        },
        |_, x, a| sum += x[0] + a.a_body,
    )
    .unwrap();
    let after = allocations();
    assert!(sum.is_finite());
    assert_eq!(after - before, 0, "allocations during 30 000 steps");
}
