//! `sandvib simulate`: one scenario through the full nonlinear model, written as CSV.

use crate::files::{ModelFiles, load_scenario, scenario_torque, write_atomic};
use anyhow::{Context, Result};
use sandvib_model::scenario::Scenario;
use sandvib_model::sim::{AUX_NAMES, STATE_NAMES, STATE_UNITS};
use sandvib_model::{Params, Plant, Simulator, Surface, Trajectory};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    model: ModelFiles,
    /// Scenario file: torque profile, initial speed, duration, optional surface.
    #[arg(long)]
    scenario: PathBuf,
    /// Output CSV file.
    #[arg(long)]
    out: PathBuf,
}

/// Simulates a scenario from its file.
pub fn simulate(p: &Params, sc: &Scenario, scenario_path: &Path) -> Result<Trajectory> {
    let torque = scenario_torque(sc, scenario_path, p)?;
    let plant = Plant::new(p);
    let surface = match &sc.surface {
        Some(spec) => {
            Surface::new(spec).with_context(|| format!("{}: [surface]", scenario_path.display()))?
        }
        None => Surface::flat(),
    };
    let sim = Simulator::new(&plant, &surface, sc.internal_step)?;
    let v = &p.vehicle;
    let v0 = sc.initial_speed;
    use sandvib_model::sim::TorqueInput;
    let x0 = plant.initial_state(
        v0 / v.tire_radius * v.gear_ratio,
        v0 / v.tire_radius,
        v0,
        torque.torque(0.0),
        surface.eval(0.0).0,
    );
    let tr = sim
        .simulate(&torque, x0, 0.0, 1.0 / sc.output_rate, sc.samples())
        .with_context(|| format!("simulating {}", scenario_path.display()))?;
    Ok(tr)
}

/// The trajectory as CSV: time, the nine states, then the algebraic outputs, SI units in
/// the header.
pub fn to_csv(tr: &Trajectory) -> String {
    let mut s = String::with_capacity(tr.t.len() * 200);
    s += "t[s]";
    for (n, u) in STATE_NAMES.iter().zip(STATE_UNITS) {
        let _ = write!(s, ",{n}[{u}]");
    }
    for (n, u) in AUX_NAMES {
        let _ = write!(s, ",{n}[{u}]");
    }
    s += "\n";
    for ((t, x), a) in tr.t.iter().zip(&tr.x).zip(&tr.aux) {
        let _ = write!(s, "{t:.6}");
        for v in x.iter().chain(a.to_array().iter()) {
            let _ = write!(s, ",{v:.9e}");
        }
        s += "\n";
    }
    s
}

pub fn run(args: &Args) -> Result<()> {
    let p = args.model.load()?;
    let sc = load_scenario(&args.scenario)?;
    let tr = simulate(&p, &sc, &args.scenario)?;
    write_atomic(&args.out, to_csv(&tr).as_bytes())?;
    eprintln!("wrote {} samples to {}", tr.t.len(), args.out.display());
    Ok(())
}
