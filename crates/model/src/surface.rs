//! The sand surface height disturbance `h(x)`: band-limited random height along the distance.
//!
//! The surface is a sum of sinusoids with wavelengths spread log-uniformly over a band,
//! random phases from a seeded generator, scaled to a given RMS. It is tabulated once on a
//! fine distance grid (with its slope) so that evaluating it inside the integrator costs two
//! table reads instead of dozens of `sin` calls per right-hand-side evaluation.
//! Every wavenumber is a whole multiple of `2π / length`, so the surface is exactly periodic
//! with that length and repeats seamlessly beyond it.

use crate::error::{ModelError, Result};

/// How a surface is generated. Deterministic for a given value of this struct.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct SurfaceSpec {
    /// RMS height in m.
    pub rms: f64,
    /// Shortest wavelength in m.
    #[serde(default = "default_wl_min")]
    pub wavelength_min: f64,
    /// Longest wavelength in m.
    #[serde(default = "default_wl_max")]
    pub wavelength_max: f64,
    /// Seed of the random phases.
    #[serde(default)]
    pub seed: u64,
    /// Tabulated length in m before the surface repeats.
    #[serde(default = "default_length")]
    pub length: f64,
}

fn default_wl_min() -> f64 {
    0.3
}
fn default_wl_max() -> f64 {
    4.0
}
fn default_length() -> f64 {
    1000.0
}

/// Number of sinusoids: enough that the height looks random, few enough to tabulate quickly.
const COMPONENTS: usize = 48;

/// A tabulated surface. Cheap to evaluate, `Sync`, shared by reference between simulations.
#[derive(Debug, Clone)]
pub struct Surface {
    inv_dx: f64,
    /// Height and slope at each grid point.
    table: Vec<(f64, f64)>,
}

/// SplitMix64: a tiny, fully specified generator, so that a seed gives the same surface on
/// every platform and every version of every dependency.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

impl Surface {
    /// Builds and tabulates the surface described by `spec`.
    pub fn new(spec: &SurfaceSpec) -> Result<Surface> {
        let bad = |name: &str, value: f64, reason: &str| ModelError::BadOption {
            name: format!("surface.{name}"),
            value: value.to_string(),
            reason: reason.to_string(),
        };
        if !(spec.rms.is_finite() && spec.rms >= 0.0 && spec.rms < 0.5) {
            return Err(bad("rms", spec.rms, "must be in [0, 0.5) m"));
        }
        if !(spec.wavelength_min.is_finite() && spec.wavelength_min > 0.01) {
            return Err(bad(
                "wavelength_min",
                spec.wavelength_min,
                "must be above 0.01 m",
            ));
        }
        if !(spec.wavelength_max.is_finite() && spec.wavelength_max >= spec.wavelength_min) {
            return Err(bad(
                "wavelength_max",
                spec.wavelength_max,
                "must be at least wavelength_min",
            ));
        }
        if !(spec.length.is_finite() && spec.length >= spec.wavelength_max && spec.length <= 1e5) {
            return Err(bad(
                "length",
                spec.length,
                "must be in [wavelength_max, 1e5] m",
            ));
        }
        let k0 = std::f64::consts::TAU / spec.length;
        let mut rng = SplitMix64(spec.seed ^ 0x5A4D_5649_4200_0001);
        let (lmin, lmax) = (spec.wavelength_min.ln(), spec.wavelength_max.ln());
        // Equal amplitudes: each sinusoid contributes a²/2 to the variance.
        let amp = spec.rms * (2.0 / COMPONENTS as f64).sqrt();
        let comps: Vec<(f64, f64)> = (0..COMPONENTS)
            .map(|i| {
                // Stratified log-uniform wavelengths avoid both gaps and a periodic pattern.
                let u = (i as f64 + rng.next_f64()) / COMPONENTS as f64;
                let k = std::f64::consts::TAU / (lmin + u * (lmax - lmin)).exp();
                // A whole number of periods over the length makes the repetition seamless.
                let k = (k / k0).round().max(1.0) * k0;
                let phase = std::f64::consts::TAU * rng.next_f64();
                (k, phase)
            })
            .collect();
        // Twenty points per shortest wavelength keep linear interpolation within ~1 % of the height.
        let n = (spec.length / (spec.wavelength_min / 20.0)).ceil() as usize;
        let dx = spec.length / n as f64;
        let table = (0..=n)
            .map(|j| {
                let x = j as f64 * dx;
                comps.iter().fold((0.0, 0.0), |(h, dh), &(k, ph)| {
                    let (s, c) = (k * x + ph).sin_cos();
                    (h + amp * s, dh + amp * k * c)
                })
            })
            .collect();
        Ok(Surface {
            inv_dx: 1.0 / dx,
            table,
        })
    }

    /// A flat surface (h = 0 everywhere).
    pub fn flat() -> Surface {
        Surface {
            inv_dx: 1.0,
            table: vec![(0.0, 0.0), (0.0, 0.0)],
        }
    }

    /// Height `h(x)` in m and slope `dh/dx` at distance `x` in m.
    #[inline]
    pub fn eval(&self, x: f64) -> (f64, f64) {
        let n = self.table.len() - 1;
        let mut pos = x * self.inv_dx;
        // The remainder is costly; a run rarely leaves the first period.
        if !(0.0..n as f64).contains(&pos) {
            pos = pos.rem_euclid(n as f64);
        }
        let i = (pos as usize).min(n - 1);
        let w = pos - i as f64;
        let (h0, d0) = self.table[i];
        let (h1, d1) = self.table[i + 1];
        (h0 + w * (h1 - h0), d0 + w * (d1 - d0))
    }
}
