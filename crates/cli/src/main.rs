//! `sandvib`: the command line. The subcommands live in the `sandvib` library crate; the
//! pipeline they run lives in `sandvib_pipeline`.

use sandvib::{check_cmd, commands, history_cmd, inspect};

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

/// Vehicle dynamics on dry sand: fit the paper's model, calibrate the vibration controller,
/// and prove both against measured runs.
#[derive(Debug, Parser)]
#[command(name = "sandvib", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print the poles, zeros and coefficients of the linear plant G_p(s) (SPEC §4).
    Linearize(commands::LinearizeArgs),
    /// Simulate the full nonlinear model for a scenario and write every state and output as CSV.
    Simulate(commands::SimulateArgs),
    /// List the topics (MCAP), channel groups and channels (MDF 4) or columns (CSV) of a log
    /// with counts, rates and spans.
    Inspect {
        /// The log file (.mcap, .mf4/.mdf or .csv), or a pipeline file (.toml): then what
        /// ingest's checks find in each of its runs (masks, gaps, sorted and duplicate
        /// samples).
        log: PathBuf,
        /// Print JSON for scripts.
        #[arg(long)]
        json: bool,
        /// CSV field separator.
        #[arg(long, default_value = ",")]
        separator: String,
        /// CSV numbers use a decimal comma.
        #[arg(long)]
        decimal_comma: bool,
    },
    /// Read every run of a pipeline and write one aligned CSV per run plus ingest.json.
    Ingest {
        /// The pipeline file (TOML).
        pipeline: PathBuf,
        /// Output directory (created; an existing one is refused unless --force).
        #[arg(long)]
        out: PathBuf,
        /// Replace the contents of an existing output directory.
        #[arg(long)]
        force: bool,
    },
    /// Simulate the runs of a plan and write them as a data logger would (MCAP, CSV).
    #[command(alias = "synth")]
    Generate {
        /// The plan file (TOML): per run a vehicle, a sand, a scenario and the log formats.
        plan: PathBuf,
        /// Output directory (created; an existing one is refused unless --force).
        #[arg(long)]
        out: PathBuf,
        /// Replace the contents of an existing output directory.
        #[arg(long)]
        force: bool,
        /// Also write each run's simulated truth at 1 kHz as `<name>.truth.csv`.
        #[arg(long)]
        truth: bool,
    },
    /// Design the vibration controller (SPEC §5), check it, and write calibration.dcm and .json.
    Synthesize(commands::SynthArgs),
    /// List the values that differ between two calibration files, DCM, CDFX or JSON, of one
    /// format or two (exit status 1 when any differ).
    DiffCal {
        /// The first calibration file.
        a: PathBuf,
        /// The second calibration file.
        b: PathBuf,
    },
    /// Put the controller into the ECU's own calibration: ECU_CAL (a DCM or CDFX of any tool)
    /// with the controller's labels replaced, or added where the A2L has them, every other
    /// entry exactly as it was; checked against the A2L before anything is written.
    MergeCal {
        /// The ECU's calibration file (DCM or CDFX).
        ecu_cal: PathBuf,
        /// The controller's calibration (sandvib's DCM, CDFX or JSON).
        controller_cal: PathBuf,
        /// The merged file (same format and encoding as ECU_CAL).
        #[arg(long)]
        out: PathBuf,
        /// The ECU's A2L: every label checked (kind, size, limits); labels ECU_CAL lacks are added.
        #[arg(long)]
        a2l: Option<PathBuf>,
        /// Replace an existing output file.
        #[arg(long)]
        force: bool,
    },
    /// Fit the sand and traction parameters to the pipeline's fit runs; writes fit.json and sand-fitted.toml.
    Fit {
        /// The pipeline file (TOML).
        pipeline: PathBuf,
        /// Output directory (created; an existing one is refused unless --force).
        #[arg(long)]
        out: PathBuf,
        /// Replace the contents of an existing output directory.
        #[arg(long)]
        force: bool,
    },
    /// Compare a run's outputs with a committed baseline (the CI gate); writes DIR/junit.xml
    /// and exits with status 1 when any check fails.
    Check {
        /// The run's output directory (from `sandvib run`).
        dir: PathBuf,
        /// The baseline file (TOML).
        #[arg(long, required_unless_present = "write_baseline")]
        baseline: Option<PathBuf>,
        /// Instead of checking, write a baseline from DIR to this file.
        #[arg(long, conflicts_with = "baseline")]
        write_baseline: Option<PathBuf>,
    },
    /// Compare test days: several `run` output directories, in the date order of their logs;
    /// writes history.json, history.html and plots/ into --out.
    History {
        /// The `run` output directories (at least two).
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Draw this baseline's tolerance bands (the file `check --baseline` reads).
        #[arg(long)]
        baseline: Option<PathBuf>,
        /// Output directory.
        #[arg(long, default_value = "history")]
        out: PathBuf,
        /// Replace the contents of an existing output directory.
        #[arg(long)]
        force: bool,
    },
    /// Run a pipeline: ingest, fit, synthesize, validate and report, into a directory.
    Run {
        /// The pipeline file (TOML).
        pipeline: PathBuf,
        /// Output directory (created; an existing one is refused unless --force).
        #[arg(long)]
        out: PathBuf,
        /// Replace the contents of an existing output directory.
        #[arg(long)]
        force: bool,
    },
}

fn main() -> ExitCode {
    // A panic inside the MCAP or protobuf-descriptor parsers on a corrupt log is caught by
    // ingest and reported as an error naming the file; Rust's panic message on top of it
    // would read like a crash. Every other panic is still printed.
    let report = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if !sandvib_ingest::mcap_read::panic_becomes_error() {
            report(info);
        }
    }));
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Linearize(args) => commands::linearize(&args),
        Command::Simulate(args) => commands::simulate(&args),
        Command::Inspect {
            log,
            json,
            separator,
            decimal_comma,
        } => inspect::inspect(&log, json, &separator, decimal_comma),
        Command::Ingest {
            pipeline,
            out,
            force,
        } => commands::ingest(&pipeline, &out, force),
        Command::Generate {
            plan,
            out,
            force,
            truth,
        } => commands::generate(&plan, &out, force, truth),
        Command::Fit {
            pipeline,
            out,
            force,
        } => commands::fit(&pipeline, &out, force),
        Command::Synthesize(args) => commands::synthesize_cmd(&args),
        Command::DiffCal { a, b } => match commands::diff_cal(&a, &b) {
            Ok(true) => return ExitCode::FAILURE,
            other => other.map(|_| ()),
        },
        Command::MergeCal {
            ecu_cal,
            controller_cal,
            out,
            a2l,
            force,
        } => commands::merge_cal(&ecu_cal, &controller_cal, &out, a2l.as_deref(), force),
        Command::Run {
            pipeline,
            out,
            force,
        } => commands::run(&pipeline, &out, force),
        Command::History {
            dirs,
            baseline,
            out,
            force,
        } => history_cmd::run(&dirs, baseline.as_deref(), &out, force).map(|_| ()),
        Command::Check {
            dir,
            baseline,
            write_baseline,
        } => match (baseline, write_baseline) {
            (_, Some(path)) => check_cmd::write_baseline(&dir, &path),
            (Some(b), None) => match check_cmd::run(&b, &dir) {
                Ok(false) => return ExitCode::FAILURE,
                other => other.map(|_| ()),
            },
            (None, None) => unreachable!("clap requires one of them"),
        },
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // `{:#}` prints the whole chain: what failed, and why, down to the root cause.
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
