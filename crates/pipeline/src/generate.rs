//! Synthetic test days: every run of a plan simulated and written as a data logger would
//! (MCAP with protobuf or JSON messages, CSV), with the simulated truth on request.

use crate::error::{PipelineError, Result};
use crate::inputs::{load_params, load_scenario, read_text, relative_to};
use crate::progress::{Artifact, Obs};
use crate::run::{Sink, put};
use sandvib_ingest::generate::{LogFormat, Plan, Recording};
use std::collections::BTreeMap;
use std::path::Path;

/// Simulates every run of a plan and writes its logs and truth.
pub fn logs(plan_path: &Path, truth_csv: bool, obs: &Obs, sink: &mut dyn Sink) -> Result<()> {
    let plan: Plan =
        toml::from_str(&read_text(plan_path)?).map_err(|source| PipelineError::Toml {
            origin: plan_path.display().to_string(),
            what: "invalid generation plan",
            source: Box::new(source),
        })?;
    for (i, r) in plan.runs.iter().enumerate() {
        let p = load_params(
            &relative_to(plan_path, &r.vehicle),
            &relative_to(plan_path, &r.sand),
        )?;
        let sc_path = relative_to(plan_path, &r.scenario);
        let sc = load_scenario(&sc_path)?;
        let cal_path = r.calibration.as_ref().map(|c| relative_to(plan_path, c));
        let cal = cal_path
            .as_deref()
            .map(crate::inputs::load_calibration)
            .transpose()?;
        let (truth, torque_request) =
            crate::stage::simulate::simulate_with(&p, &sc, &sc_path, cal.as_ref())?;
        let mut metadata = BTreeMap::from([
            ("run".to_string(), r.name.clone()),
            ("vehicle".to_string(), r.vehicle.clone()),
            ("sand".to_string(), r.sand.clone()),
            ("scenario".to_string(), r.scenario.clone()),
            ("seed".to_string(), r.seed.to_string()),
            ("generator".to_string(), crate::tool()),
            (
                "vib_control".to_string(),
                if cal.is_some() { "on" } else { "off" }.to_string(),
            ),
        ]);
        let mut attachments = Vec::new();
        if let (Some(path), Some(c)) = (&r.calibration, &cal) {
            metadata.insert("calibration".to_string(), path.clone());
            attachments.push((
                "calibration.dcm".to_string(),
                "text/x-dcm".to_string(),
                sandvib_calib::to_dcm(c).into_bytes(),
            ));
        }
        let start_ns = match &r.start {
            None => sandvib_ingest::generate::BASE_NS,
            Some(s) => sandvib_ingest::utc::parse(s).map_err(|e| {
                PipelineError::invalid(plan_path.display(), format!("run `{}`: start: {e}", r.name))
            })?,
        };
        let rec = Recording {
            truth: &truth,
            torque_request: &torque_request,
            vib_control: cal.is_some(),
            tire_radius: p.vehicle.tire_radius,
            seed: r.seed,
            metadata,
            attachments,
            start_ns,
        };
        let mut mcap_written = 0;
        for f in &r.formats {
            let (file, bytes) = match f {
                LogFormat::Csv => (
                    format!("{}.csv", r.name),
                    sandvib_ingest::generate::to_csv(&rec),
                ),
                LogFormat::McapProtobuf | LogFormat::McapJson => {
                    let stem = if mcap_written == 0 {
                        r.name.clone()
                    } else {
                        format!("{}.json", r.name)
                    };
                    mcap_written += 1;
                    (
                        format!("{stem}.mcap"),
                        sandvib_ingest::generate::to_mcap(&rec, *f == LogFormat::McapProtobuf)?,
                    )
                }
            };
            obs.note(&format!(
                "({}/{}) {}: {} bytes",
                i + 1,
                plan.runs.len(),
                file,
                bytes.len()
            ));
            put(sink, Artifact::new(file, bytes))?;
        }
        if truth_csv {
            let truth = sandvib_ingest::generate::truth_csv(&rec);
            put(sink, Artifact::new(format!("{}.truth.csv", r.name), truth))?;
        }
    }
    Ok(())
}
