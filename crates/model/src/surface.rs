//! The sand surface height disturbance `h(x)`: band-limited random height along the distance.
//!
//! The surface is a sum of sinusoids with wavelengths spread log-uniformly over a band,
//! random phases from a seeded generator, scaled to a given RMS. The amplitudes follow a
//! road-like displacement spectrum `G_d(n) ∝ n⁻ʷ` (ISO 8608; waviness `w`, default 2) over
//! the band, so that long undulations carry most of the height, as on a real course: with
//! log-spaced components (density ∝ 1/n) that is an amplitude² ∝ n^(1−w) per component.
//! An optional texture (a second band of short wavelengths with its own RMS, flat in
//! log wavenumber as the first generator had it) adds the fine ripple. It is tabulated once on a
//! fine distance grid (with its slope) so that evaluating it inside the integrator costs two
//! table reads instead of dozens of `sin` calls per right-hand-side evaluation.
//! Every wavenumber is a whole multiple of `2π / length`, so the surface is exactly periodic
//! with that length and repeats seamlessly beyond it.

use crate::error::{ModelError, Result};
use crate::rng::SplitMix64;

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
    /// Waviness `w` of the displacement spectrum `∝ n⁻ʷ` over the band (ISO 8608: 2).
    #[serde(default = "default_waviness")]
    pub waviness: f64,
    /// Optional short-wavelength texture added to the band, RMS in m (0: none).
    #[serde(default)]
    pub texture_rms: f64,
    /// The texture's band, m.
    #[serde(default = "default_texture_min")]
    pub texture_wavelength_min: f64,
    #[serde(default = "default_texture_max")]
    pub texture_wavelength_max: f64,
}

fn default_waviness() -> f64 {
    2.0
}
fn default_texture_min() -> f64 {
    0.05
}
fn default_texture_max() -> f64 {
    0.3
}

impl SurfaceSpec {
    /// A band of `rms` m over `wavelength_min`–`wavelength_max` m with the default waviness
    /// and no texture.
    pub fn band(rms: f64, wavelength_min: f64, wavelength_max: f64, seed: u64) -> SurfaceSpec {
        SurfaceSpec {
            rms,
            wavelength_min,
            wavelength_max,
            seed,
            length: default_length(),
            waviness: default_waviness(),
            texture_rms: 0.0,
            texture_wavelength_min: default_texture_min(),
            texture_wavelength_max: default_texture_max(),
        }
    }
}

fn default_wl_min() -> f64 {
    0.3
}
fn default_wl_max() -> f64 {
    10.0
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
    /// A measured profile ends: beyond its last point the height stays (a generated
    /// surface repeats instead).
    ends: bool,
}

/// The sinusoids of one band: `(wavenumber, phase, amplitude)`, amplitudes for a spectrum
/// `∝ n⁻ʷ` scaled so that the band's RMS is `rms`.
fn band_components(
    rng: &mut SplitMix64,
    k0: f64,
    (wl_min, wl_max): (f64, f64),
    rms: f64,
    waviness: f64,
) -> Vec<(f64, f64, f64)> {
    let (lmin, lmax) = (wl_min.ln(), wl_max.ln());
    let mut comps: Vec<(f64, f64, f64)> = (0..COMPONENTS)
        .map(|i| {
            // Stratified log-uniform wavelengths avoid both gaps and a periodic pattern.
            let u = (i as f64 + rng.uniform_from_zero()) / COMPONENTS as f64;
            let k = std::f64::consts::TAU / (lmin + u * (lmax - lmin)).exp();
            // A whole number of periods over the length makes the repetition seamless.
            let k = (k / k0).round().max(1.0) * k0;
            let phase = std::f64::consts::TAU * rng.uniform_from_zero();
            (k, phase, k.powf(0.5 * (1.0 - waviness)))
        })
        .collect();
    // Each sinusoid contributes a²/2 to the variance.
    let var: f64 = comps.iter().map(|c| 0.5 * c.2 * c.2).sum();
    let scale = if var > 0.0 { rms / var.sqrt() } else { 0.0 };
    for c in &mut comps {
        c.2 *= scale;
    }
    comps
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
        if !(spec.waviness.is_finite() && (0.0..=4.0).contains(&spec.waviness)) {
            return Err(bad("waviness", spec.waviness, "must be in [0, 4]"));
        }
        if !(spec.texture_rms.is_finite() && (0.0..0.5).contains(&spec.texture_rms)) {
            return Err(bad(
                "texture_rms",
                spec.texture_rms,
                "must be in [0, 0.5) m",
            ));
        }
        if spec.texture_rms > 0.0
            && !(spec.texture_wavelength_min > 0.01
                && spec.texture_wavelength_max >= spec.texture_wavelength_min
                && spec.texture_wavelength_max <= spec.length)
        {
            return Err(bad(
                "texture_wavelength_min",
                spec.texture_wavelength_min,
                "the texture band must lie in (0.01 m, length] with min ≤ max",
            ));
        }
        let k0 = std::f64::consts::TAU / spec.length;
        let mut rng = SplitMix64::new(spec.seed ^ 0x5A4D_5649_4200_0001);
        let mut comps = band_components(
            &mut rng,
            k0,
            (spec.wavelength_min, spec.wavelength_max),
            spec.rms,
            spec.waviness,
        );
        if spec.texture_rms > 0.0 {
            comps.extend(band_components(
                &mut rng,
                k0,
                (spec.texture_wavelength_min, spec.texture_wavelength_max),
                spec.texture_rms,
                1.0,
            ));
        }
        let shortest = if spec.texture_rms > 0.0 {
            spec.wavelength_min.min(spec.texture_wavelength_min)
        } else {
            spec.wavelength_min
        };
        // Twenty points per shortest wavelength keep linear interpolation within ~1 % of the height.
        let n = (spec.length / (shortest / 20.0)).ceil() as usize;
        let dx = spec.length / n as f64;
        let table = (0..=n)
            .map(|j| {
                let x = j as f64 * dx;
                comps.iter().fold((0.0, 0.0), |(h, dh), &(k, ph, amp)| {
                    let (s, c) = (k * x + ph).sin_cos();
                    (h + amp * s, dh + amp * k * c)
                })
            })
            .collect();
        Ok(Surface {
            inv_dx: 1.0 / dx,
            table,
            ends: false,
        })
    }

    /// A surface from a profile: heights `h` at distances `x` (ascending, from 0), for
    /// example the height a Kalman filter estimated under a measured run. Tabulated every
    /// `dx` m by linear interpolation, the slope by central differences; before the first
    /// and after the last point the height stays at its end value.
    pub fn from_profile(x: &[f64], h: &[f64], dx: f64) -> Result<Surface> {
        let bad = |name: &str, value: String, reason: &str| ModelError::BadOption {
            name: format!("surface profile {name}"),
            value,
            reason: reason.to_string(),
        };
        if x.len() != h.len() || x.len() < 2 {
            return Err(bad(
                "length",
                format!("{} distances, {} heights", x.len(), h.len()),
                "needs at least two points, as many heights as distances",
            ));
        }
        if let Some(i) = (0..x.len()).find(|&i| !(x[i].is_finite() && h[i].is_finite())) {
            return Err(bad(
                "point",
                format!("{i}: x = {}, h = {}", x[i], h[i]),
                "must be finite",
            ));
        }
        if let Some(i) = (1..x.len()).find(|&i| x[i] < x[i - 1]) {
            return Err(bad(
                "distance",
                format!("{} after {}", x[i], x[i - 1]),
                "must not decrease",
            ));
        }
        if !(dx.is_finite() && dx > 0.0) {
            return Err(bad("dx", dx.to_string(), "must be positive"));
        }
        let span = x[x.len() - 1].max(dx);
        let n = ((span / dx).ceil() as usize).clamp(1, 10_000_000);
        let dx = span / n as f64;
        let mut j = 0;
        let heights: Vec<f64> = (0..=n)
            .map(|k| {
                let xk = k as f64 * dx;
                while j + 2 < x.len() && x[j + 1] < xk {
                    j += 1;
                }
                let (x0, x1) = (x[j], x[j + 1]);
                if xk <= x0 {
                    h[j]
                } else if xk >= x1 {
                    h[j + 1]
                } else {
                    h[j] + (h[j + 1] - h[j]) * (xk - x0) / (x1 - x0)
                }
            })
            .collect();
        let table = (0..=n)
            .map(|k| {
                let (a, b) = (k.saturating_sub(1), (k + 1).min(n));
                let slope = (heights[b] - heights[a]) / ((b - a) as f64 * dx);
                (heights[k], slope)
            })
            .collect();
        Ok(Surface {
            inv_dx: 1.0 / dx,
            table,
            ends: true,
        })
    }

    /// A flat surface (h = 0 everywhere).
    pub fn flat() -> Surface {
        Surface {
            inv_dx: 1.0,
            table: vec![(0.0, 0.0), (0.0, 0.0)],
            ends: false,
        }
    }

    /// Height `h(x)` in m and slope `dh/dx` at distance `x` in m.
    #[inline]
    pub fn eval(&self, x: f64) -> (f64, f64) {
        let n = self.table.len() - 1;
        let mut pos = x * self.inv_dx;
        if !(0.0..n as f64).contains(&pos) {
            if self.ends {
                let (h, _) = self.table[if pos < 0.0 { 0 } else { n }];
                return (h, 0.0);
            }
            // The remainder is costly; a run rarely leaves the first period.
            pos = pos.rem_euclid(n as f64);
        }
        let i = (pos as usize).min(n - 1);
        let w = pos - i as f64;
        let (h0, d0) = self.table[i];
        let (h1, d1) = self.table[i + 1];
        (h0 + w * (h1 - h0), d0 + w * (d1 - d0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A profile of a 2 m sine sampled every 5 cm, tabulated every centimetre: the height
    /// and slope between the samples are the sine's to the interpolation error (A(kΔ)²/8 and
    /// AkΔ/2 with Δ = 5 cm), and past the end the height stays.
    #[test]
    fn a_profile_is_followed_and_ends() {
        let k = std::f64::consts::TAU / 2.0;
        let x: Vec<f64> = (0..=200).map(|i| i as f64 * 0.05).collect();
        let h: Vec<f64> = x.iter().map(|x| 0.004 * (k * x).sin()).collect();
        let s = Surface::from_profile(&x, &h, 0.01).unwrap();
        for xi in [0.33, 1.27, 4.91, 9.5] {
            let (hv, dh) = s.eval(xi);
            assert!((hv - 0.004 * (k * xi).sin()).abs() < 2e-5, "h at {xi}");
            assert!(
                (dh - 0.004 * k * (k * xi).cos()).abs() < 2e-4,
                "slope at {xi}"
            );
        }
        let end = 0.004 * (k * 10.0).sin();
        assert_eq!(s.eval(12.0), (end, 0.0));
        assert_eq!(s.eval(-1.0).1, 0.0);
    }

    #[test]
    fn a_bad_profile_is_an_error_that_names_the_point() {
        let e = Surface::from_profile(&[0.0, 1.0, 0.5], &[0.0; 3], 0.01).unwrap_err();
        assert!(e.to_string().contains("0.5 after 1"), "{e}");
        let e = Surface::from_profile(&[0.0, 1.0], &[0.0], 0.01).unwrap_err();
        assert!(e.to_string().contains("2 distances, 1 heights"), "{e}");
        let e = Surface::from_profile(&[0.0, f64::NAN], &[0.0, 0.0], 0.01).unwrap_err();
        assert!(e.to_string().contains("1: x = NaN"), "{e}");
    }
}
