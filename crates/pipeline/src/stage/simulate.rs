//! Simulating scenarios: one scenario file through the full nonlinear model (open loop, or
//! closed with a calibration's controller), and the pipeline's `[[simulate]]` scenarios
//! with the fitted parameters (paper Fig. 10).

use crate::config::PipelineFile;
use crate::error::{Context, PipelineError, Result};
use crate::inputs::{load_scenario, scenario_torque};
use crate::outputs::{ScenarioSummary, finite};
use crate::progress::{Artifact, Obs};
use sandvib_calib::Calibration;
use sandvib_model::control::{Controller, closed_loop};
use sandvib_model::scenario::Scenario;
use sandvib_model::signal::welch;
use sandvib_model::sim::{AUX_NAMES, STATE_NAMES, STATE_UNITS};
use sandvib_model::sim::{Grid, TorqueInput};
use sandvib_model::{Params, Plant, Simulator, Surface, Trajectory};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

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
            Surface::new(spec).context_of(|| format!("{}: [surface]", scenario_path.display()))?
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
            .context_of(context)?;
        let req = tr.aux.iter().map(|a| a.t_m).collect();
        return Ok((tr, req));
    };
    let per_output = 1.0 / (sc.output_rate * cal.ts);
    let every = per_output.round() as usize;
    if every == 0 || (per_output - every as f64).abs() > 1e-9 {
        return Err(PipelineError::invalid(
            scenario_path.display(),
            format!(
                "output_rate {} Hz must divide the control rate {} Hz of the calibration",
                sc.output_rate,
                1.0 / cal.ts
            ),
        ));
    }
    let mut ctl = Controller::new(cal.coefficients, req0, x0[sandvib_model::sim::idx::OMEGA_M]);
    let n = (sc.duration / cal.ts).round() as usize + 1;
    let (tr, req) = closed_loop(
        &sim,
        &torque,
        Some(&mut ctl),
        x0,
        Grid {
            t0: 0.0,
            dt: cal.ts,
            n,
        },
    )
    .context_of(context)?;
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

/// One `[[simulate]]` scenario's result.
#[derive(Debug)]
pub struct ScenarioRun {
    pub name: String,
    pub t: Vec<f64>,
    pub slip: Vec<f64>,
    pub accel_body: Vec<f64>,
    pub summary: ScenarioSummary,
    /// The trajectory CSV.
    pub csv: Artifact,
}

/// Simulates every `[[simulate]]` scenario with the fitted parameters (paper Fig. 10).
pub fn simulate_scenarios(
    file: &PipelineFile,
    params: &BTreeMap<String, Params>,
    obs: &Obs,
) -> Result<Vec<ScenarioRun>> {
    let pipeline = &file.pipeline;
    let mut sims = Vec::new();
    for (i, entry) in pipeline.simulate.iter().enumerate() {
        let p = params.get(&entry.vehicle).ok_or_else(|| {
            PipelineError::invalid(
                file.origin(),
                format!(
                    "simulate `{}` names vehicle `{}`, which is not in [vehicles]",
                    entry.name, entry.vehicle
                ),
            )
        })?;
        let sc_path = file.resolve(&entry.scenario);
        let sc = load_scenario(&sc_path)?;
        let (tr, req) = simulate_with(p, &sc, &sc_path, None)?;
        let csv = Artifact::new(format!("{}.csv", entry.name), to_csv(&tr, &req));
        // Body-acceleration spectrum after a 2 s start-up, as SPEC §7 measures it.
        let skip = (2.0 * sc.output_rate) as usize;
        let body: Vec<f64> = tr.aux.iter().skip(skip).map(|a| a.a_body).collect();
        let spec = welch(&body, sc.output_rate, 4096);
        let peak = spec.peak(1.0, 6.0);
        let band = peak.map(|f| spec.band_rms(f / 2f64.sqrt(), f * 2f64.sqrt()));
        let v_end =
            tr.x.last()
                .map(|x| x[sandvib_model::sim::idx::V])
                .unwrap_or(f64::NAN);
        obs.note(&format!(
            "scenario ({}/{}) {}: final speed {:.2} m/s, body-acceleration peak {} Hz",
            i + 1,
            pipeline.simulate.len(),
            entry.name,
            v_end,
            peak.map_or("-".into(), |f| format!("{f:.2}")),
        ));
        sims.push(ScenarioRun {
            name: entry.name.clone(),
            t: tr.t.clone(),
            slip: tr.aux.iter().map(|a| a.slip).collect(),
            accel_body: tr.aux.iter().map(|a| a.a_body).collect(),
            summary: ScenarioSummary {
                body_accel_band_rms_m_s2: band.and_then(finite),
                body_accel_peak_hz: peak,
                file: csv.path.clone(),
                final_speed_m_s: finite(v_end),
                name: entry.name.clone(),
                samples: tr.t.len(),
                scenario: entry.scenario.clone(),
                vehicle: entry.vehicle.clone(),
            },
            csv,
        });
    }
    Ok(sims)
}
