//! Reading parameter and scenario files, and writing outputs atomically.

use anyhow::{Context, Result, bail};
use sandvib_model::scenario::{Scenario, TorqueAt, TorqueSpec};
use sandvib_model::sim::{Piecewise, Sampled, TorqueInput};
use sandvib_model::{Params, Sand, Vehicle};
use std::path::{Path, PathBuf};

pub fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))
}

/// Loads and cross-validates a vehicle file and a sand file.
pub fn load_params(vehicle: &Path, sand: &Path) -> Result<Params> {
    let (v, _) = Vehicle::from_toml(&read_text(vehicle)?, &vehicle.display().to_string())?;
    let (s, _) = Sand::from_toml(&read_text(sand)?, &sand.display().to_string())?;
    let p = Params::new(v, s);
    p.validate(&format!("{} with {}", vehicle.display(), sand.display()))?;
    Ok(p)
}

/// The `--vehicle` and `--sand` arguments that every model command takes.
#[derive(Debug, clap::Args)]
pub struct ModelFiles {
    /// Vehicle parameter file.
    #[arg(long)]
    pub vehicle: PathBuf,
    /// Sand parameter file.
    #[arg(long)]
    pub sand: PathBuf,
}

impl ModelFiles {
    pub fn load(&self) -> Result<Params> {
        load_params(&self.vehicle, &self.sand)
    }
}

pub fn load_scenario(path: &Path) -> Result<Scenario> {
    Ok(Scenario::from_toml(
        &read_text(path)?,
        &path.display().to_string(),
    )?)
}

/// A scenario's torque as motor torque, Nm: steps and ramps from the file, or a CSV column
/// (resolved relative to the scenario file).
#[derive(Debug)]
pub enum Torque {
    Piecewise(Piecewise, f64),
    Sampled(Sampled),
}

impl TorqueInput for Torque {
    fn torque(&self, t: f64) -> f64 {
        match self {
            Torque::Piecewise(p, scale) => p.at(t) * scale,
            Torque::Sampled(s) => s.at(t),
        }
    }
}

pub fn scenario_torque(sc: &Scenario, scenario_path: &Path, p: &Params) -> Result<Torque> {
    let scale = match sc.torque_at {
        TorqueAt::Motor => 1.0,
        TorqueAt::Wheel => 1.0 / p.vehicle.gear_ratio,
    };
    if let Some(pw) = sc.piecewise() {
        return Ok(Torque::Piecewise(
            pw.with_context(|| format!("{}: [torque]", scenario_path.display()))?,
            scale,
        ));
    }
    let TorqueSpec::Csv {
        file,
        column,
        time_column,
    } = &sc.torque
    else {
        unreachable!("piecewise() covers steps and ramps");
    };
    let path = relative_to(scenario_path, file);
    let (t, v) = read_csv_columns(&path, time_column, column)?;
    let values: Vec<f64> = v.iter().map(|x| x * scale).collect();
    resample_uniform(&path, &t, &values)
}

/// A path named inside a file, taken relative to that file's directory.
pub fn relative_to(file: &Path, named: &str) -> PathBuf {
    let named = Path::new(named);
    if named.is_absolute() {
        named.to_path_buf()
    } else {
        file.parent().unwrap_or(Path::new(".")).join(named)
    }
}

/// Two numeric columns of a comma-separated file with a header row. This is a torque
/// profile for the simulator, not a data-logger export: those go through the ingest crate.
fn read_csv_columns(path: &Path, tcol: &str, vcol: &str) -> Result<(Vec<f64>, Vec<f64>)> {
    let text = read_text(path)?;
    let mut lines = text.lines().enumerate();
    let (_, header) = lines
        .next()
        .with_context(|| format!("{}: empty file", path.display()))?;
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let find = |name: &str| {
        names.iter().position(|n| *n == name).with_context(|| {
            format!(
                "{}: no column `{name}` (columns: {})",
                path.display(),
                names.join(", ")
            )
        })
    };
    let (it, iv) = (find(tcol)?, find(vcol)?);
    let (mut t, mut v) = (Vec::new(), Vec::new());
    for (n, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let cell = |i: usize, name: &str| -> Result<f64> {
            let raw = cells
                .get(i)
                .with_context(|| format!("{}:{}: no cell for `{name}`", path.display(), n + 1))?;
            let x: f64 = raw.parse().with_context(|| {
                format!(
                    "{}:{}: `{name}` = {raw:?} is not a number",
                    path.display(),
                    n + 1
                )
            })?;
            if !x.is_finite() {
                bail!(
                    "{}:{}: `{name}` = {raw} is not finite",
                    path.display(),
                    n + 1
                );
            }
            Ok(x)
        };
        t.push(cell(it, tcol)?);
        v.push(cell(iv, vcol)?);
    }
    if t.len() < 2 {
        bail!(
            "{}: column `{vcol}` needs at least two samples",
            path.display()
        );
    }
    if let Some(k) = t.windows(2).position(|w| w[1] <= w[0]) {
        bail!(
            "{}: time column `{tcol}` does not increase at row {} ({} then {})",
            path.display(),
            k + 3,
            t[k],
            t[k + 1]
        );
    }
    Ok((t, v))
}

/// Resamples an increasing-time series onto a uniform grid at its finest spacing.
fn resample_uniform(path: &Path, t: &[f64], v: &[f64]) -> Result<Torque> {
    let dt = t
        .windows(2)
        .map(|w| w[1] - w[0])
        .fold(f64::MAX, f64::min)
        .max(1e-4);
    let n = ((t[t.len() - 1] - t[0]) / dt).floor() as usize + 1;
    let pw = Piecewise::new(t.iter().cloned().zip(v.iter().cloned()).collect())
        .with_context(|| format!("{}: torque samples", path.display()))?;
    let values = (0..n).map(|k| pw.at(t[0] + k as f64 * dt)).collect();
    Ok(Torque::Sampled(Sampled::new(t[0], dt, values)?))
}

/// Writes `contents` to `path` through a temporary file in the same directory and a rename,
/// so that a failure never leaves a half-written file under the final name.
pub fn write_atomic(path: &Path, contents: &[u8]) -> Result<()> {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .with_context(|| format!("{}: not a file path", path.display()))?;
    let tmp = dir.join(format!(
        ".{}.tmp{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    std::fs::write(&tmp, contents).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path)
        .with_context(|| format!("cannot rename {} to {}", tmp.display(), path.display()))
}

/// SHA-256 of a file, hex: the provenance of every input log.
pub fn sha256_file(path: &Path) -> Result<String> {
    use sha2::{Digest, Sha256};
    use std::io::Read;
    let mut f =
        std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = f
            .read(&mut buf)
            .with_context(|| format!("cannot read {}", path.display()))?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}
