//! `sandvib linearize`: the linear plant G_p(s) of SPEC §4 for a vehicle on a sand.

use crate::files::ModelFiles;
use anyhow::{Result, bail};
use sandvib_model::{Factored, Gp, Params, Region};
use serde_json::json;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    model: ModelFiles,
    /// Traction region: linear (K = K_t), nonlinear (K = K_slip), or operating (K = dF/ds at --slip).
    #[arg(long, value_parser = ["linear", "nonlinear", "operating"], default_value = "nonlinear")]
    region: String,
    /// Slip speed of the operating point, m/s (with --region operating).
    #[arg(long)]
    slip: Option<f64>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn region_of(name: &str, slip: Option<f64>) -> Result<Region> {
    Ok(match (name, slip) {
        ("linear", None) => Region::Linear,
        ("nonlinear", None) => Region::NonLinear,
        ("operating", Some(s)) if s.is_finite() => Region::Operating { slip: s },
        ("operating", _) => bail!("--region operating needs a finite --slip in m/s"),
        (_, Some(_)) => bail!("--slip is only used with --region operating"),
        (other, None) => bail!("unknown region {other:?}"),
    })
}

/// G_p, its factors, and the JSON object `linearize --json` prints.
pub fn analyse(p: &Params, region: Region) -> Result<(Gp, Factored, serde_json::Value)> {
    let gp = Gp::new(p, region)?;
    let f = gp.factor()?;
    let modes = |m: &[sandvib_model::Mode]| {
        m.iter()
            .map(|m| json!({"freq_hz": m.freq_hz(), "zeta": m.zeta, "omega_rad_s": m.omega}))
            .collect::<Vec<_>>()
    };
    let value = json!({
        "region": region.label(),
        "traction_slope": gp.slope,
        "poles": modes(&f.poles),
        "zeros": modes(&f.zeros),
        "m_p": f.m_p,
        "m_p1": f.m_p1(),
        "alpha": gp.alpha,
        "beta": gp.beta,
    });
    Ok((gp, f, value))
}

/// The human-readable table of one analysis.
pub fn table(gp: &Gp, f: &Factored, region: Region) -> String {
    let mut s = format!(
        "G_p(s), {} region (traction slope K = {:.6} N s/m)\n",
        region.label(),
        gp.slope
    );
    s += "  factor   freq [Hz]   zeta\n";
    for (name, m) in [
        ("pole 1", f.poles[0]),
        ("pole 2", f.poles[1]),
        ("zero 1", f.zeros[0]),
        ("zero 2", f.zeros[1]),
    ] {
        s += &format!("  {name}  {:>10.4}  {:>7.4}\n", m.freq_hz(), m.zeta);
    }
    s += &format!("  M_p = {:.6}   M_p1 = {:.6}\n", f.m_p, f.m_p1());
    let coef = |c: &[f64; 5]| {
        c.iter()
            .map(|v| format!("{v:.6e}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    s += &format!("  alpha (s^4..s^0) = [{}]\n", coef(&gp.alpha));
    s += &format!("  beta  (s^4..s^0) = [{}]\n", coef(&gp.beta));
    s
}

pub fn run(args: &Args) -> Result<()> {
    let p = args.model.load()?;
    let region = region_of(&args.region, args.slip)?;
    let (gp, f, value) = analyse(&p, region)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&value)?);
    } else {
        print!("{}", table(&gp, &f, region));
    }
    Ok(())
}
