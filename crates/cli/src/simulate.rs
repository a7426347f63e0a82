//! `sandvib simulate`: one scenario through the full nonlinear model, written as CSV.

use crate::files::{ModelFiles, load_scenario, scenario_torque, write_atomic};
use anyhow::{Context, Result};
use sandvib_calib::Calibration;
use sandvib_model::control::{Controller, closed_loop};
use sandvib_model::scenario::Scenario;
use sandvib_model::sim::TorqueInput;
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
    /// Close the loop with the vibration controller of this calibration (.dcm, .cdfx or .json):
    /// the scenario's torque becomes the torque request.
    #[arg(long)]
    calibration: Option<PathBuf>,
}

/// Simulates a scenario from its file; with a calibration, in closed loop with its
/// controller at its control period (the scenario's torque is then the request).
/// Returns the trajectory and the torque request at each output sample.
pub fn simulate_with(
    p: &Params,
    sc: &Scenario,
    scenario_path: &Path,
    calibration: Option<&Calibration>,
) -> Result<(Trajectory, Vec<f64>)> {
    let torque = scenario_torque(sc, scenario_path, p)?;
    let plant = Plant::new(p);
    let surface = match &sc.surface {
        Some(spec) => {
            Surface::new(spec).with_context(|| format!("{}: [surface]", scenario_path.display()))?
        }
        None => Surface::flat(),
    };
    let sim = Simulator::new(&plant, &surface, sc.internal_step)?;
    let req0 = torque.torque(0.0);
    let x0 = plant.rolling_state(sc.initial_speed, req0, surface.eval(0.0).0);
    let context = || format!("simulating {}", scenario_path.display());
    let Some(cal) = calibration else {
        let tr = sim
            .simulate(&torque, x0, 0.0, 1.0 / sc.output_rate, sc.samples())
            .with_context(context)?;
        let req = tr.aux.iter().map(|a| a.t_m).collect();
        return Ok((tr, req));
    };
    let per_output = 1.0 / (sc.output_rate * cal.ts);
    let every = per_output.round() as usize;
    if every == 0 || (per_output - every as f64).abs() > 1e-9 {
        anyhow::bail!(
            "{}: output_rate {} Hz must divide the control rate {} Hz of the calibration",
            scenario_path.display(),
            sc.output_rate,
            1.0 / cal.ts
        );
    }
    let mut ctl = Controller::new(cal.coefficients, req0, x0[sandvib_model::sim::idx::OMEGA_M]);
    let n = (sc.duration / cal.ts).round() as usize + 1;
    let (tr, req) =
        closed_loop(&sim, &torque, Some(&mut ctl), x0, 0.0, cal.ts, n).with_context(context)?;
    // Keep every `every`-th control period as an output sample.
    fn pick<T: Copy>(v: &[T], every: usize) -> Vec<T> {
        v.iter().step_by(every).copied().collect()
    }
    Ok((
        Trajectory {
            t: pick(&tr.t, every),
            x: pick(&tr.x, every),
            aux: pick(&tr.aux, every),
        },
        pick(&req, every),
    ))
}

/// The trajectory as CSV: time, the nine states, then the algebraic outputs, SI units in
/// the header.
pub fn to_csv(tr: &Trajectory, request: &[f64]) -> String {
    let mut s = String::with_capacity(tr.t.len() * 220);
    s += "t[s],torque_request[Nm]";
    for (n, u) in STATE_NAMES.iter().zip(STATE_UNITS) {
        let _ = write!(s, ",{n}[{u}]");
    }
    for (n, u) in AUX_NAMES {
        let _ = write!(s, ",{n}[{u}]");
    }
    s += "\n";
    for (((t, x), a), r) in tr.t.iter().zip(&tr.x).zip(&tr.aux).zip(request) {
        let _ = write!(s, "{t:.6},{r:.9e}");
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
    let cal = args
        .calibration
        .as_deref()
        .map(crate::calib_cmd::load_calibration)
        .transpose()?;
    let (tr, req) = simulate_with(&p, &sc, &args.scenario, cal.as_ref())?;
    write_atomic(&args.out, to_csv(&tr, &req).as_bytes())?;
    eprintln!("wrote {} samples to {}", tr.t.len(), args.out.display());
    Ok(())
}
