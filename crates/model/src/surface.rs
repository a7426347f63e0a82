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
//!
//! As the independent `open-surfaces` generator draws a course (issue 32), the band can
//! instead have many sinusoids spaced uniformly in wavenumber (`spacing = "uniform"`,
//! amplitude² ∝ n⁻ʷ each), complex-Gaussian amplitudes around the spectrum (Rayleigh
//! magnitudes: one realization's band RMS spreads as a real one's does, where fixed
//! amplitudes give every realization nearly the same), and a tyre envelope: the height
//! averaged over the contact length, exact on a sum of sinusoids as a `sinc(k L / 2)` gain on
//! each. Why: where our generator and the independent one disagreed about what is hard
//! (the steeper surface part moved f0 out of its interval on our long bands, not on the
//! independent `dunes`), these are what differed; the defaults keep every bit as it was.
//!
//! Two things real courses have that a stationary band does not (issue 32; the independent
//! `open-surfaces` days have both): a corrugation (washboard), a sinusoid whose phase wanders
//! as a random walk (`Var[φ(x + d) − φ(x)] = D·d`, tied back to its start at `length` so the
//! repetition stays seamless), and an RMS that changes along the course (the band's height
//! times a factor going linearly from 1 at x = 0 to `rms_end / rms` at `rms_ramp` m and
//! staying there; with it the surface jumps back at `length`, 1 km by default, far beyond a
//! run).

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
    /// Optional corrugation: amplitude, m (0: none), wavelength, m, and its phase's random
    /// walk, rad² per m (0: a fixed phase).
    #[serde(default)]
    pub corrugation_amplitude: f64,
    #[serde(default = "default_corrugation_wavelength")]
    pub corrugation_wavelength: f64,
    #[serde(default = "default_phase_diffusion")]
    pub corrugation_phase_diffusion: f64,
    /// Optional non-stationary RMS: the band's RMS at `rms_ramp` m and beyond, m (none: the
    /// band is stationary).
    #[serde(default)]
    pub rms_end: Option<f64>,
    #[serde(default = "default_rms_ramp")]
    pub rms_ramp: f64,
    /// How the band's sinusoids are drawn: their number, spaced log-uniformly (the default,
    /// 48) or uniformly in wavenumber, with amplitudes fixed by the spectrum (the default)
    /// or complex-Gaussian around it (`random_amplitudes`: Rayleigh magnitudes, the
    /// expected RMS the band's).
    #[serde(
        default = "default_components",
        skip_serializing_if = "is_default_components"
    )]
    pub components: usize,
    #[serde(default, skip_serializing_if = "is_log")]
    pub spacing: Spacing,
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub random_amplitudes: bool,
    /// The tyre's contact length, m (0: none): the height applied is the profile averaged
    /// over it, centred on the contact point, a `sinc(k L / 2)` low-pass on every sinusoid.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub envelope_length: f64,
}

/// How the band's wavenumbers are spread.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Spacing {
    /// Log-uniform (stratified): as many per decade at every wavelength.
    #[default]
    Log,
    /// Uniform in wavenumber (stratified), as a discrete spectrum of a long course has them:
    /// most of them at short wavelengths, few long ones.
    Uniform,
}

fn default_components() -> usize {
    COMPONENTS
}
fn is_default_components(n: &usize) -> bool {
    *n == COMPONENTS
}
fn is_log(s: &Spacing) -> bool {
    *s == Spacing::Log
}
fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// The open-surfaces course's washboard: 0.6 m, its phase diffusing by 1 rad² per 20 m.
fn default_corrugation_wavelength() -> f64 {
    0.6
}
fn default_phase_diffusion() -> f64 {
    0.05
}
fn default_rms_ramp() -> f64 {
    180.0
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
            corrugation_amplitude: 0.0,
            corrugation_wavelength: default_corrugation_wavelength(),
            corrugation_phase_diffusion: default_phase_diffusion(),
            rms_end: None,
            rms_ramp: default_rms_ramp(),
            components: COMPONENTS,
            spacing: Spacing::Log,
            random_amplitudes: false,
            envelope_length: 0.0,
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

/// The most sinusoids a band may have: 5 000 over 1 000 m at 2 cm tabulate in about 8 s
/// (7.4–8.0 s measured here), one `sin_cos` per sinusoid and grid point.
const MAX_COMPONENTS: usize = 5000;

/// The band's and the texture's options in range.
fn check_band(spec: &SurfaceSpec) -> Result<()> {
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
    if !(1..=MAX_COMPONENTS).contains(&spec.components) {
        return Err(bad(
            "components",
            spec.components as f64,
            &format!("must be in [1, {MAX_COMPONENTS}]"),
        ));
    }
    if !(spec.envelope_length.is_finite() && (0.0..=1.0).contains(&spec.envelope_length)) {
        return Err(bad(
            "envelope_length",
            spec.envelope_length,
            "must be in [0, 1] m",
        ));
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
    Ok(())
}

fn check_corrugation_and_ramp(spec: &SurfaceSpec) -> Result<()> {
    let bad = |name: &str, value: f64, reason: &str| ModelError::BadOption {
        name: format!("surface.{name}"),
        value: value.to_string(),
        reason: reason.to_string(),
    };
    if !(spec.corrugation_amplitude.is_finite() && (0.0..0.5).contains(&spec.corrugation_amplitude))
    {
        return Err(bad(
            "corrugation_amplitude",
            spec.corrugation_amplitude,
            "must be in [0, 0.5) m",
        ));
    }
    if spec.corrugation_amplitude > 0.0 {
        if !(spec.corrugation_wavelength > 0.01 && spec.corrugation_wavelength <= spec.length) {
            return Err(bad(
                "corrugation_wavelength",
                spec.corrugation_wavelength,
                "must be in (0.01 m, length]",
            ));
        }
        if !(spec.corrugation_phase_diffusion.is_finite()
            && spec.corrugation_phase_diffusion >= 0.0)
        {
            return Err(bad(
                "corrugation_phase_diffusion",
                spec.corrugation_phase_diffusion,
                "must be a non-negative rad²/m",
            ));
        }
    }
    if let Some(end) = spec.rms_end {
        if !(end.is_finite() && (0.0..0.5).contains(&end)) {
            return Err(bad("rms_end", end, "must be in [0, 0.5) m"));
        }
        if spec.rms.is_nan() || spec.rms <= 0.0 {
            return Err(bad("rms_end", end, "needs a positive rms to scale from"));
        }
        if !(spec.rms_ramp.is_finite() && spec.rms_ramp > 0.0) {
            return Err(bad(
                "rms_ramp",
                spec.rms_ramp,
                "must be a positive distance, m",
            ));
        }
    }
    Ok(())
}

/// Step of the corrugation's phase walk, m; between knots the phase is interpolated
/// linearly (the open-surfaces generator uses 2 m knots and a cubic spline).
const PHASE_STEP: f64 = 2.0;

/// A washboard `A sin(k x + φ(x))` with a random-walk phase φ tied back to its start at the
/// surface's length (a Brownian bridge), so that the surface still repeats seamlessly.
#[derive(Debug, Clone)]
struct Corrugation {
    amplitude: f64,
    k: f64,
    /// φ at the knots `j · step`.
    phase: Vec<f64>,
    step: f64,
}

impl Corrugation {
    fn new(spec: &SurfaceSpec, rng: &mut SplitMix64) -> Corrugation {
        let k0 = std::f64::consts::TAU / spec.length;
        let k = ((std::f64::consts::TAU / spec.corrugation_wavelength) / k0)
            .round()
            .max(1.0)
            * k0;
        let knots = (spec.length / PHASE_STEP).ceil().max(1.0) as usize;
        let step = spec.length / knots as f64;
        let sd = (spec.corrugation_phase_diffusion * step).sqrt();
        let mut phase = Vec::with_capacity(knots + 1);
        phase.push(std::f64::consts::TAU * rng.uniform_from_zero());
        for _ in 0..knots {
            let last = *phase.last().expect("one knot");
            phase.push(last + sd * rng.normal());
        }
        // The bridge: the walk less its drift, so that φ(length) = φ(0).
        let drift = (phase[knots] - phase[0]) / knots as f64;
        for (j, p) in phase.iter_mut().enumerate() {
            *p -= drift * j as f64;
        }
        Corrugation {
            // The envelope at its mean wavenumber (its phase walks slowly beside the
            // contact length: 2 m steps against 0.2 m).
            amplitude: spec.corrugation_amplitude * envelope_gain(k, spec.envelope_length),
            k,
            phase,
            step,
        }
    }

    /// Height and slope at `x` (within the length).
    fn at(&self, x: f64) -> (f64, f64) {
        let u = (x / self.step).max(0.0);
        let j = (u as usize).min(self.phase.len() - 2);
        let w = u - j as f64;
        let (p0, p1) = (self.phase[j], self.phase[j + 1]);
        let phi = p0 + w * (p1 - p0);
        let dphi = (p1 - p0) / self.step;
        let (s, c) = (self.k * x + phi).sin_cos();
        (self.amplitude * s, self.amplitude * (self.k + dphi) * c)
    }
}

/// The band's RMS factor along the course: 1 at x = 0 to `rms_end / rms` at `rms_ramp`.
#[derive(Debug, Clone, Copy)]
struct Ramp {
    end: f64,
    length: f64,
}

impl Ramp {
    fn of(spec: &SurfaceSpec) -> Ramp {
        match spec.rms_end {
            Some(end) if spec.rms > 0.0 => Ramp {
                end: end / spec.rms,
                length: spec.rms_ramp,
            },
            _ => Ramp {
                end: 1.0,
                length: 1.0,
            },
        }
    }

    /// The factor and its slope at `x`.
    fn factor(self, x: f64) -> (f64, f64) {
        if x >= self.length {
            (self.end, 0.0)
        } else {
            let slope = (self.end - 1.0) / self.length;
            (1.0 + slope * x.max(0.0), slope)
        }
    }
}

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

/// How one band's sinusoids are drawn ([`SurfaceSpec::components`] and the options beside it).
#[derive(Debug, Clone, Copy)]
struct Draw {
    components: usize,
    spacing: Spacing,
    random_amplitudes: bool,
}

impl Draw {
    /// The generator's first draw: 48 log-spaced sinusoids of fixed amplitudes.
    const FIXED: Draw = Draw {
        components: COMPONENTS,
        spacing: Spacing::Log,
        random_amplitudes: false,
    };

    fn of(spec: &SurfaceSpec) -> Draw {
        Draw {
            components: spec.components,
            spacing: spec.spacing,
            random_amplitudes: spec.random_amplitudes,
        }
    }
}

/// The sinusoids of one band: `(wavenumber, phase, amplitude)`, amplitudes for a spectrum
/// `∝ n⁻ʷ` scaled so that the band's (expected) RMS is `rms`.
fn band_components(
    rng: &mut SplitMix64,
    k0: f64,
    (wl_min, wl_max): (f64, f64),
    (rms, waviness): (f64, f64),
    draw: Draw,
) -> Vec<(f64, f64, f64)> {
    let (lmin, lmax) = (wl_min.ln(), wl_max.ln());
    let (kmin, kmax) = (
        std::f64::consts::TAU / wl_max,
        std::f64::consts::TAU / wl_min,
    );
    let n = draw.components;
    let mut comps: Vec<(f64, f64, f64)> = (0..n)
        .map(|i| {
            // Stratified wavelengths avoid both gaps and a periodic pattern.
            let u = (i as f64 + rng.uniform_from_zero()) / n as f64;
            let (k, amp) = match draw.spacing {
                // Density ∝ 1/k: amplitude² ∝ k^(1−w) per component for a PSD ∝ k^−w.
                Spacing::Log => {
                    let k = std::f64::consts::TAU / (lmin + u * (lmax - lmin)).exp();
                    (k, 0.5 * (1.0 - waviness))
                }
                // Uniform density: amplitude² ∝ k^−w.
                Spacing::Uniform => (kmin + u * (kmax - kmin), -0.5 * waviness),
            };
            // A whole number of periods over the length makes the repetition seamless.
            let k = (k / k0).round().max(1.0) * k0;
            let phase = std::f64::consts::TAU * rng.uniform_from_zero();
            (k, phase, k.powf(amp))
        })
        .collect();
    // Each sinusoid contributes a²/2 to the variance: scaled on the expected variance, so
    // that random amplitudes keep the spread a real course's band has.
    let var: f64 = comps.iter().map(|c| 0.5 * c.2 * c.2).sum();
    let scale = if var > 0.0 { rms / var.sqrt() } else { 0.0 };
    for c in &mut comps {
        c.2 *= scale;
        if draw.random_amplitudes {
            // The magnitude of a complex Gaussian of that mean square: √(−ln u), E = 1.
            c.2 *= (-(1.0 - rng.uniform_from_zero()).ln()).sqrt();
        }
    }
    comps
}

/// The tyre envelope's gain on a sinusoid of wavenumber `k`: its average over the contact
/// length `l` centred on the point, `sin(k l / 2) / (k l / 2)` (1 where `l` is 0).
fn envelope_gain(k: f64, l: f64) -> f64 {
    let u = 0.5 * k * l;
    if u.abs() < 1e-9 { 1.0 } else { u.sin() / u }
}

impl Surface {
    /// Builds and tabulates the surface described by `spec`.
    pub fn new(spec: &SurfaceSpec) -> Result<Surface> {
        check_band(spec)?;
        check_corrugation_and_ramp(spec)?;
        let k0 = std::f64::consts::TAU / spec.length;
        let mut rng = SplitMix64::new(spec.seed ^ 0x5A4D_5649_4200_0001);
        let mut comps = band_components(
            &mut rng,
            k0,
            (spec.wavelength_min, spec.wavelength_max),
            (spec.rms, spec.waviness),
            Draw::of(spec),
        );
        if spec.texture_rms > 0.0 {
            comps.extend(band_components(
                &mut rng,
                k0,
                (spec.texture_wavelength_min, spec.texture_wavelength_max),
                (spec.texture_rms, 1.0),
                Draw::FIXED,
            ));
        }
        for c in &mut comps {
            c.2 *= envelope_gain(c.0, spec.envelope_length);
        }
        let mut shortest = if spec.texture_rms > 0.0 {
            spec.wavelength_min.min(spec.texture_wavelength_min)
        } else {
            spec.wavelength_min
        };
        if spec.corrugation_amplitude > 0.0 {
            shortest = shortest.min(spec.corrugation_wavelength);
        }
        // Twenty points per shortest wavelength keep linear interpolation within ~1 % of the height.
        let n = (spec.length / (shortest / 20.0)).ceil() as usize;
        let dx = spec.length / n as f64;
        // Drawn after the band's and the texture's, so that a surface without a corrugation
        // keeps the bits it had before there was one.
        let corrugation =
            (spec.corrugation_amplitude > 0.0).then(|| Corrugation::new(spec, &mut rng));
        let ramp = Ramp::of(spec);
        let table = (0..=n)
            .map(|j| {
                let x = j as f64 * dx;
                let (h, dh) = comps.iter().fold((0.0, 0.0), |(h, dh), &(k, ph, amp)| {
                    let (s, c) = (k * x + ph).sin_cos();
                    (h + amp * s, dh + amp * k * c)
                });
                let (f, df) = ramp.factor(x);
                let (hc, dhc) = corrugation.as_ref().map_or((0.0, 0.0), |c| c.at(x));
                (h * f + hc, dh * f + h * df + dhc)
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
