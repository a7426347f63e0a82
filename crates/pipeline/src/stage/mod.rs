//! The stages of `sandvib run` after ingest, each a function from the earlier stages' typed
//! results to its own: [`fit`] (the sand and traction parameters, the clock check),
//! [`calibrate`] (the plant's modes and the controller's calibration, with its checks),
//! [`validate`] (replays, pairs and verdicts), [`simulate`] (the `[[simulate]]` scenarios)
//! and [`report`] (figures, tables and `report.html`). [`crate::run`] calls them in order.

pub mod calibrate;
pub mod fit;
pub mod report;
pub mod simulate;
pub mod validate;
