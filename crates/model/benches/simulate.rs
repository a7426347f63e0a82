//! Speed of the full nonlinear simulation: 15 s of the shipped EV at a 1 kHz output rate
//! with the default 0.5 ms internal step, on a 5 mm RMS sand surface.
//!
//! Run with `cargo bench -p sandvib-model --bench simulate`.

use sandvib_model::{Params, Plant, Sand, Simulator, Surface, SurfaceSpec, Vehicle};

fn main() {
    divan::main();
}

fn shipped_ev() -> Params {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data-samples");
    let read = |p: &str| std::fs::read_to_string(format!("{root}/{p}")).unwrap();
    let (vehicle, _) = Vehicle::from_toml(&read("vehicles/ev-csuv.toml"), "ev-csuv.toml").unwrap();
    let (sand, _) = Sand::from_toml(&read("sand/dry-sand.toml"), "dry-sand.toml").unwrap();
    Params::new(vehicle, sand)
}

#[divan::bench(sample_count = 50)]
fn ev_15s_1khz(bencher: divan::Bencher) {
    let params = shipped_ev();
    let plant = Plant::new(&params);
    let surface = Surface::new(&SurfaceSpec {
        rms: 0.005,
        wavelength_min: 0.2,
        wavelength_max: 1.0,
        seed: 1,
        length: 1000.0,
        // Equal amplitudes: the short-wavelength texture these tests were written for.
        waviness: 1.0,
        ..SurfaceSpec::band(0.0, 1.0, 1.0, 0)
    })
    .unwrap();
    let sim = Simulator::new(&plant, &surface, 5e-4).unwrap();
    let t_m = 2000.0 / params.vehicle.gear_ratio;
    let x0 = plant.rolling_state(3.0, t_m, 0.0);
    let torque = move |_t: f64| t_m;
    bencher.bench_local(|| sim.simulate(&torque, x0, 0.0, 1e-3, 15_001).unwrap());
}
