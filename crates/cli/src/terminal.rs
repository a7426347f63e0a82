//! What the binary prints: the pipeline's progress on stderr, results on stdout.

use sandvib_ident::Progress;
use sandvib_pipeline::Observer;
use sandvib_pipeline::stage::fit::FitStage;

/// Writes `text` to stdout; a reader that went away (`| head`) ends the output quietly
/// instead of panicking in `print!`.
pub fn out(text: &str) -> std::io::Result<()> {
    use std::io::Write;
    match std::io::stdout().lock().write_all(text.as_bytes()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => r,
    }
}

/// Prints the pipeline's progress to stderr, as `sandvib run` always has.
#[derive(Debug, Default)]
pub struct Terminal;

impl Observer for Terminal {
    fn stage(&self, index: usize, count: usize, name: &str, what: &str) {
        eprintln!("[{index}/{count}] {name}: {what}");
    }
    fn stage_done(&self, name: &str, seconds: f64) {
        eprintln!("      {name} took {seconds:.2} s");
    }
    fn note(&self, line: &str) {
        eprintln!("  {line}");
    }
    fn warning(&self, text: &str) {
        eprintln!("  warning: {text}");
    }
    /// One line per solver iteration, so a long fit shows that it moves.
    fn iteration(&self, p: &Progress) {
        eprintln!(
            "  {}iteration {:>3}  cost {:.6e}  step {:.3e}",
            p.context(),
            p.iteration,
            p.cost,
            p.step
        );
    }
}

/// The fit's table of estimates and its closing line, on stdout.
pub fn print_fit(fit: &FitStage) {
    let res = &fit.result;
    println!(
        "{:<10} {:>14} {:>12} {:>28}  unit",
        "parameter", "estimate", "std error", "95 % interval"
    );
    for (i, id) in fit.settings.free.iter().enumerate() {
        let info = id.info();
        println!(
            "{:<10} {:>14.6e} {:>12.4e} [{:>12.5e}, {:>12.5e}]  {}",
            info.name, res.estimate[i], res.std_error[i], res.ci95[i].0, res.ci95[i].1, info.unit
        );
    }
    println!(
        "cost {:.6e} -> {:.6e} in {} iterations, {} simulations, {:.2} s",
        res.cost_initial, res.cost_final, res.iterations, res.simulations, fit.report.wall_time_s
    );
    for note in sandvib_ident::pem::mismatch::estimated_notes(res) {
        println!("surface: {note}");
    }
    for w in &res.warnings {
        println!("warning: {w}");
    }
}
