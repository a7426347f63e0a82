//! Reading the pipeline's inputs: parameter and scenario files, torque profiles, and the
//! hashes of the logs. The pipeline reads its inputs itself (the logs through `ingest`);
//! every output goes back to the binary as bytes, which writes them.

use crate::error::{Context, PipelineError, Result};
use sandvib_calib::Calibration;
use sandvib_model::scenario::{Scenario, TorqueAt, TorqueSpec};
use sandvib_model::sim::{Piecewise, Sampled, TorqueInput};
use sandvib_model::{Params, Sand, Vehicle};
use std::path::{Path, PathBuf};

/// A file's text.
pub fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|source| PipelineError::Read {
        path: path.to_path_buf(),
        source,
    })
}

/// A file written by an ECU tool (DCM, CDFX, A2L), in whatever encoding the tool wrote it
/// (`sandvib_calib::text`), and its name for messages: the path, with how it was read where
/// that was not plain UTF-8.
pub fn read_tool_text(path: &Path) -> Result<(String, String)> {
    let bytes = std::fs::read(path).map_err(|source| PipelineError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let d = sandvib_calib::text::decode(&bytes);
    let origin = match d.note() {
        Some(note) => format!("{} ({note})", path.display()),
        None => path.display().to_string(),
    };
    Ok((d.text, origin))
}

/// Loads and cross-validates a vehicle file and a sand file.
pub fn load_params(vehicle: &Path, sand: &Path) -> Result<Params> {
    let (v, _) = Vehicle::from_toml(&read_text(vehicle)?, &vehicle.display().to_string())?;
    let (s, _) = Sand::from_toml(&read_text(sand)?, &sand.display().to_string())?;
    let p = Params::new(v, s);
    p.validate(&format!("{} with {}", vehicle.display(), sand.display()))?;
    Ok(p)
}

/// A scenario file.
pub fn load_scenario(path: &Path) -> Result<Scenario> {
    Ok(Scenario::from_toml(
        &read_text(path)?,
        &path.display().to_string(),
    )?)
}

/// A file's extension in lower case: what decides a calibration file's format.
pub fn extension(path: &Path) -> Option<String> {
    path.extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
}

/// Reads a calibration from a `.dcm`, `.cdfx` or `.json` file, by its extension (DCM when
/// it has none we know).
pub fn load_calibration(path: &Path) -> Result<Calibration> {
    let (text, origin) = read_tool_text(path)?;
    Ok(match extension(path).as_deref() {
        Some("json") => sandvib_calib::from_json(&text, &origin)?,
        Some("cdfx") => sandvib_calib::from_cdfx(&text, &origin)?,
        _ => sandvib_calib::from_dcm(&text, &origin)?,
    })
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

/// The torque of scenario `sc`, read from `scenario_path` (a CSV column is resolved against
/// it).
pub fn scenario_torque(sc: &Scenario, scenario_path: &Path, p: &Params) -> Result<Torque> {
    let scale = match sc.torque_at {
        TorqueAt::Motor => 1.0,
        TorqueAt::Wheel => 1.0 / p.vehicle.gear_ratio,
    };
    if let Some(pw) = sc.piecewise() {
        return Ok(Torque::Piecewise(
            pw.context_of(|| format!("{}: [torque]", scenario_path.display()))?,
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

/// Two numeric columns of a comma-separated file with a header row. This is a torque
/// profile for the simulator, not a data-logger export: those go through the ingest crate.
fn read_csv_columns(path: &Path, tcol: &str, vcol: &str) -> Result<(Vec<f64>, Vec<f64>)> {
    let text = read_text(path)?;
    let at = path.display();
    let mut lines = text.lines().enumerate();
    let (_, header) = lines
        .next()
        .ok_or_else(|| PipelineError::invalid(&at, "empty file"))?;
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let find = |name: &str| {
        names.iter().position(|n| *n == name).ok_or_else(|| {
            PipelineError::invalid(
                &at,
                format!("no column `{name}` (columns: {})", names.join(", ")),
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
        let row = format!("{at}:{}", n + 1);
        let cell = |i: usize, name: &str| -> Result<f64> {
            let raw = cells
                .get(i)
                .ok_or_else(|| PipelineError::invalid(&row, format!("no cell for `{name}`")))?;
            match raw.parse::<f64>() {
                Ok(x) if x.is_finite() => Ok(x),
                Ok(_) => Err(PipelineError::invalid(
                    &row,
                    format!("`{name}` = {raw} is not finite"),
                )),
                Err(e) => Err(PipelineError::invalid(
                    &row,
                    format!("`{name}` = {raw:?} is not a number: {e}"),
                )),
            }
        };
        t.push(cell(it, tcol)?);
        v.push(cell(iv, vcol)?);
    }
    if t.len() < 2 {
        return Err(PipelineError::invalid(
            &at,
            format!("column `{vcol}` needs at least two samples"),
        ));
    }
    if let Some(k) = t.windows(2).position(|w| w[1] <= w[0]) {
        return Err(PipelineError::invalid(
            &at,
            format!(
                "time column `{tcol}` does not increase at row {} ({} then {})",
                k + 3,
                t[k],
                t[k + 1]
            ),
        ));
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
        .context_of(|| format!("{}: torque samples", path.display()))?;
    let values = (0..n).map(|k| pw.at(t[0] + k as f64 * dt)).collect();
    Ok(Torque::Sampled(Sampled::new(t[0], dt, values)?))
}

/// SHA-256 of bytes, hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// SHA-256 of a file, hex: the provenance of every input log.
pub fn sha256_file(path: &Path) -> Result<String> {
    use sha2::{Digest, Sha256};
    use std::io::Read;
    let read_err = |source| PipelineError::Read {
        path: path.to_path_buf(),
        source,
    };
    let mut f = std::fs::File::open(path).map_err(read_err)?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = f.read(&mut buf).map_err(read_err)?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}
