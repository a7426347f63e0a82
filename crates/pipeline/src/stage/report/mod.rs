//! The report stage: the figures a vehicle engineer would otherwise make by hand, as
//! `plots/<name>.png` and `.svg`, and `report.html` (verdicts, parameters, figures), all
//! assembled from the other stages' results: nothing is fitted, synthesized or read again.
//!
//! [`figures`] describes every figure and [`tables`] every table from the stages' results
//! ([`inputs::ReportInputs`]); [`page`] renders the figures and assembles the page.

pub mod figures;
pub mod inputs;
pub mod page;
pub mod tables;

pub use inputs::ReportInputs;
pub use page::{render_plots, report};
