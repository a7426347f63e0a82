//! The `sandvib` command-line tool as a library: the subcommands and the pipeline stages,
//! so that the binary stays a thin clap front end and the fuzz targets can reach the
//! pipeline-file reader. Every subcommand reads its files here, hands text and numbers to
//! the library crates, and writes its outputs atomically.

pub mod calib_cmd;
pub mod check_cmd;
pub mod files;
pub mod fit_cmd;
pub mod history_cmd;
pub mod ingest_cmd;
pub mod linearize;
pub mod report_cmd;
pub mod run;
pub mod simulate;
pub mod validate_cmd;
