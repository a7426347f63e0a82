//! Alignment: cleaned series onto one uniform time grid, with polars.
//!
//! The grid covers the span every channel covers (no extrapolation). Continuous signals are
//! low-passed (zero phase) before they are decimated, then linearly interpolated onto the
//! grid with `interpolate_by`; flags are held with a backward as-of join.

use crate::config::{Canonical, IngestOptions};
use crate::error::{IngestError, Result};
use crate::raw::CleanSeries;
use polars::prelude::*;
use sandvib_model::signal::{Biquad, filtfilt};

fn polars_err(file: &str, e: PolarsError) -> IngestError {
    IngestError::Polars {
        file: file.to_string(),
        message: e.to_string(),
    }
}

/// Median sample interval, s.
fn median_dt(t: &[f64]) -> f64 {
    let mut d: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    sandvib_model::signal::median(&mut d).unwrap_or(f64::INFINITY)
}

/// The aligned table: column `t` (s from the first grid point) and one column per signal.
pub fn align(file: &str, series: &[CleanSeries], opts: &IngestOptions) -> Result<(DataFrame, f64)> {
    let run_err = |message: String| IngestError::Run {
        file: file.to_string(),
        message,
    };
    if !(opts.rate.is_finite() && opts.rate >= 10.0 && opts.rate <= 100_000.0) {
        return Err(run_err(format!(
            "grid rate {} Hz is outside [10, 100000] Hz",
            opts.rate
        )));
    }
    let start = series.iter().map(|s| s.t[0]).fold(f64::MIN, f64::max);
    let end = series
        .iter()
        .map(|s| *s.t.last().expect("cleaned series are non-empty"))
        .fold(f64::MAX, f64::min);
    let span = end - start;
    if span.is_nan() || span < opts.min_duration {
        return Err(run_err(format!(
            "the channels overlap for {:.3} s only (from {start:.3} s to {end:.3} s), shorter than min_duration = {} s",
            span.max(0.0),
            opts.min_duration
        )));
    }
    let n = (span * opts.rate).floor() as usize + 1;
    // Clamped so that rounding never puts the last grid point past the last sample.
    let grid: Vec<f64> = (0..n)
        .map(|k| (start + k as f64 / opts.rate).min(end))
        .collect();
    let mut columns: Vec<Column> = vec![Column::new(
        "t".into(),
        grid.iter().map(|g| g - start).collect::<Vec<f64>>(),
    )];
    let grid_col = Column::new("t".into(), grid.clone());
    for s in series {
        let name = s.signal.name();
        let values = if s.signal.is_flag() {
            hold(file, &grid_col, s)?
        } else {
            let native = 1.0 / median_dt(&s.t);
            if native > 1.05 * opts.rate {
                // Anti-alias before decimating: two Butterworth sections at 0.4 of the grid
                // rate, run forward and backward so that the signal is not delayed. The
                // series itself stays as sampled (identification uses it).
                let lp = Biquad::butterworth_lowpass(0.4 * opts.rate, native);
                let mut v = s.v.clone();
                filtfilt(&[lp, lp], &mut v);
                interpolate(file, &grid, &s.t, &v)?
            } else {
                interpolate(file, &grid, &s.t, &s.v)?
            }
        };
        columns.push(Column::new(name.into(), values));
    }
    let df = DataFrame::new(n, columns).map_err(|e| polars_err(file, e))?;
    Ok((df, start))
}

/// Linear interpolation of (t, v) onto `grid` with polars: the samples and the grid points
/// (as nulls) in one time-sorted column, `interpolate_by` time, then the grid rows.
fn interpolate(file: &str, grid: &[f64], t: &[f64], v: &[f64]) -> Result<Vec<f64>> {
    let mut times = Vec::with_capacity(grid.len() + t.len());
    let mut vals: Vec<Option<f64>> = Vec::with_capacity(grid.len() + t.len());
    let mut is_grid = Vec::with_capacity(grid.len() + t.len());
    let (mut i, mut j) = (0, 0);
    while i < t.len() || j < grid.len() {
        // Merge the two sorted sequences.
        if j < grid.len() && i < t.len() && t[i] == grid[j] {
            // A sample on a grid point is that grid point's value: one row, not two, so
            // that a grid point on the last sample does not trail it as a null.
            times.push(grid[j]);
            vals.push(Some(v[i]));
            is_grid.push(true);
            i += 1;
            j += 1;
        } else if j >= grid.len() || (i < t.len() && t[i] < grid[j]) {
            times.push(t[i]);
            vals.push(Some(v[i]));
            is_grid.push(false);
            i += 1;
        } else {
            times.push(grid[j]);
            vals.push(None);
            is_grid.push(true);
            j += 1;
        }
    }
    let by = Column::new("t".into(), times);
    let s = Column::new("v".into(), vals);
    let out = interpolate_by(&s, &by, true).map_err(|e| polars_err(file, e))?;
    let out = out.f64().map_err(|e| polars_err(file, e))?;
    let res: Vec<f64> = out
        .iter()
        .zip(is_grid)
        .filter_map(|(x, g)| g.then_some(x))
        .map(|x| x.unwrap_or(f64::NAN))
        .collect();
    if res.iter().any(|x| x.is_nan()) {
        return Err(IngestError::Polars {
            file: file.to_string(),
            message: "interpolation left a grid point without a value".into(),
        });
    }
    Ok(res)
}

/// Zero-order hold of a flag onto the grid: a backward as-of join. `allow_eq` and
/// `check_sortedness` are set explicitly (PITFALLS: both default to false).
fn hold(file: &str, grid: &Column, s: &CleanSeries) -> Result<Vec<f64>> {
    let left = DataFrame::new(grid.len(), vec![grid.clone()]).map_err(|e| polars_err(file, e))?;
    let right = DataFrame::new(
        s.t.len(),
        vec![
            Column::new("t_sample".into(), s.t.clone()),
            Column::new("flag".into(), s.v.clone()),
        ],
    )
    .map_err(|e| polars_err(file, e))?;
    let lk = left
        .column("t")
        .map_err(|e| polars_err(file, e))?
        .as_materialized_series()
        .clone();
    let rk = right
        .column("t_sample")
        .map_err(|e| polars_err(file, e))?
        .as_materialized_series()
        .clone();
    let joined = left
        ._join_asof(
            &right,
            &lk,
            &rk,
            AsofStrategy::Backward,
            None,
            None,
            None,
            true,
            true,
            true,
        )
        .map_err(|e| polars_err(file, e))?;
    let flag = joined.column("flag").map_err(|e| polars_err(file, e))?;
    let flag = flag.f64().map_err(|e| polars_err(file, e))?;
    // The grid starts inside every channel's span, so every grid point has a sample behind it.
    Ok(flag.iter().map(|x| x.unwrap_or(s.v[0])).collect())
}

/// Reads a column of the aligned table as f64.
pub fn column(df: &DataFrame, name: &str) -> Option<Vec<f64>> {
    let c = df.column(name).ok()?;
    Some(
        c.f64()
            .ok()?
            .iter()
            .map(|x| x.unwrap_or(f64::NAN))
            .collect(),
    )
}

/// Every canonical signal the table has.
pub fn signals(df: &DataFrame) -> Vec<Canonical> {
    df.get_column_names()
        .iter()
        .filter_map(|n| Canonical::from_name(n.as_str()))
        .collect()
}
