//! What the report is assembled from.

use crate::config::PipelineFile;
use crate::stage::calibrate::CalibrationStage;
use crate::stage::fit::FitStage;
use crate::stage::simulate::ScenarioRun;
use crate::stage::validate::Validation;
use sandvib_ingest::Ingested;
use sandvib_model::Params;
use std::collections::BTreeMap;

/// What the report is assembled from: every stage's result.
#[derive(Debug, Clone, Copy)]
pub struct ReportInputs<'a> {
    pub file: &'a PipelineFile,
    pub ingested: &'a [(String, Ingested)],
    /// The fitted parameters of every vehicle.
    pub params: &'a BTreeMap<String, Params>,
    pub fit: &'a FitStage,
    pub calibration: &'a CalibrationStage,
    pub validation: &'a Validation,
    pub scenarios: &'a [ScenarioRun],
}
