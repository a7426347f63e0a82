//! Signal metrics of SPEC §7: Welch spectra, spectral peaks, band RMS and fit percent.

use num_complex::Complex64;
use rustfft::FftPlanner;

/// A one-sided power spectral density.
#[derive(Debug, Clone, PartialEq)]
pub struct Spectrum {
    /// Frequencies, Hz.
    pub freq: Vec<f64>,
    /// Power spectral density, (unit)²/Hz.
    pub psd: Vec<f64>,
}

/// Welch's method: Hann-windowed segments of `segment` samples with 50 % overlap, each
/// detrended by its mean, averaged. `fs` is the sample rate, Hz. A signal shorter than one
/// segment is analysed as a single segment of its own length.
pub fn welch(x: &[f64], fs: f64, segment: usize) -> Spectrum {
    let n = segment.min(x.len()).max(2);
    let step = (n / 2).max(1);
    let window: Vec<f64> = (0..n)
        .map(|i| 0.5 - 0.5 * (std::f64::consts::TAU * i as f64 / n as f64).cos())
        .collect();
    let wpow: f64 = window.iter().map(|w| w * w).sum();
    let fft = FftPlanner::<f64>::new().plan_fft_forward(n);
    let bins = n / 2 + 1;
    let mut psd = vec![0.0; bins];
    let mut buf = vec![Complex64::new(0.0, 0.0); n];
    let mut count = 0usize;
    let mut start = 0;
    while start + n <= x.len() {
        let seg = &x[start..start + n];
        let mean = seg.iter().sum::<f64>() / n as f64;
        for (b, (&v, &w)) in buf.iter_mut().zip(seg.iter().zip(&window)) {
            *b = Complex64::new((v - mean) * w, 0.0);
        }
        fft.process(&mut buf);
        for (k, p) in psd.iter_mut().enumerate() {
            *p += buf[k].norm_sqr();
        }
        count += 1;
        start += step;
    }
    let scale = 1.0 / (fs * wpow * count.max(1) as f64);
    for (k, p) in psd.iter_mut().enumerate() {
        // One-sided: every bin but DC and Nyquist carries the power of its negative twin.
        let twice = k != 0 && !(n.is_multiple_of(2) && k == n / 2);
        *p *= scale * if twice { 2.0 } else { 1.0 };
    }
    Spectrum {
        freq: (0..bins).map(|k| k as f64 * fs / n as f64).collect(),
        psd,
    }
}

impl Spectrum {
    /// The frequency of the largest PSD value within `[lo, hi]` Hz, refined by a parabola
    /// through the peak bin and its neighbours. `None` when the band holds no bin.
    pub fn peak(&self, lo: f64, hi: f64) -> Option<f64> {
        let (k, _) = self
            .freq
            .iter()
            .zip(&self.psd)
            .enumerate()
            .filter(|(_, (f, _))| **f >= lo && **f <= hi)
            .max_by(|a, b| a.1.1.total_cmp(b.1.1))?;
        if k == 0 || k + 1 >= self.psd.len() {
            return Some(self.freq[k]);
        }
        let (a, b, c) = (self.psd[k - 1], self.psd[k], self.psd[k + 1]);
        let denom = a - 2.0 * b + c;
        let shift = if denom.abs() > 0.0 {
            (0.5 * (a - c) / denom).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        let df = self.freq[1] - self.freq[0];
        Some(self.freq[k] + shift * df)
    }

    /// RMS of the signal's content in `[lo, hi]` Hz: the square root of the PSD integrated
    /// over the band.
    pub fn band_rms(&self, lo: f64, hi: f64) -> f64 {
        if self.freq.len() < 2 {
            return 0.0;
        }
        let df = self.freq[1] - self.freq[0];
        self.freq
            .iter()
            .zip(&self.psd)
            .filter(|(f, _)| **f >= lo && **f <= hi)
            .map(|(_, p)| p * df)
            .sum::<f64>()
            .sqrt()
    }
}

/// Fit percent as MATLAB's `compare` (SPEC §7): `100 (1 − ‖y − ŷ‖ / ‖y − mean(y)‖)`.
/// `None` when the lengths differ or the measured signal is constant.
/// The median of `v` (the upper one of the two middle values for an even count), found in
/// place in linear time; `None` when `v` is empty.
pub fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    Some(*v.select_nth_unstable_by(mid, f64::total_cmp).1)
}

pub fn fit_percent(measured: &[f64], simulated: &[f64]) -> Option<f64> {
    if measured.len() != simulated.len() || measured.is_empty() {
        return None;
    }
    let mean = measured.iter().sum::<f64>() / measured.len() as f64;
    let err: f64 = measured
        .iter()
        .zip(simulated)
        .map(|(y, s)| (y - s).powi(2))
        .sum();
    let spread: f64 = measured.iter().map(|y| (y - mean).powi(2)).sum();
    if spread <= 0.0 {
        return None;
    }
    Some(100.0 * (1.0 - (err / spread).sqrt()))
}

/// A second-order section in direct form II transposed, `a_0 = 1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Biquad {
    pub b: [f64; 3],
    pub a: [f64; 2],
}

impl Biquad {
    /// Butterworth low-pass at `fc` Hz for sample rate `fs` Hz (bilinear transform with
    /// pre-warping, Q = 1/√2).
    pub fn butterworth_lowpass(fc: f64, fs: f64) -> Biquad {
        let k = (std::f64::consts::PI * fc / fs).tan();
        let q = std::f64::consts::FRAC_1_SQRT_2;
        let norm = 1.0 / (1.0 + k / q + k * k);
        let b0 = k * k * norm;
        Biquad {
            b: [b0, 2.0 * b0, b0],
            a: [2.0 * (k * k - 1.0) * norm, (1.0 - k / q + k * k) * norm],
        }
    }

    /// Band-pass centred at `f0` Hz with quality factor `q` (peak gain 1) for sample rate
    /// `fs` Hz (bilinear transform, RBJ cookbook form). For the band `[f0/√2, f0·√2]`,
    /// `q = √2`.
    pub fn bandpass(f0: f64, q: f64, fs: f64) -> Biquad {
        let w0 = std::f64::consts::TAU * f0 / fs;
        let alpha = w0.sin() / (2.0 * q);
        let a0 = 1.0 + alpha;
        Biquad {
            b: [alpha / a0, 0.0, -alpha / a0],
            a: [-2.0 * w0.cos() / a0, (1.0 - alpha) / a0],
        }
    }

    /// Filters `x` in place, starting from the steady state for a constant input `x[0]`
    /// (so that a signal that starts away from zero has no start-up transient).
    pub fn filter_in_place(&self, x: &mut [f64]) {
        let Some(&x0) = x.first() else { return };
        let [b0, b1, b2] = self.b;
        let [a1, a2] = self.a;
        let dc = (b0 + b1 + b2) / (1.0 + a1 + a2);
        let y0 = dc * x0;
        let mut z2 = b2 * x0 - a2 * y0;
        let mut z1 = b1 * x0 - a1 * y0 + z2;
        for v in x.iter_mut() {
            let input = *v;
            let y = b0 * input + z1;
            z1 = b1 * input - a1 * y + z2;
            z2 = b2 * input - a2 * y;
            *v = y;
        }
    }
}

/// Zero-phase filtering: the sections forward, then backward (`filtfilt`).
pub fn filtfilt(sections: &[Biquad], x: &mut [f64]) {
    for s in sections {
        s.filter_in_place(x);
    }
    x.reverse();
    for s in sections {
        s.filter_in_place(x);
    }
    x.reverse();
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The zero-phase band-pass around 3 Hz at 1 kHz: a 3 Hz sine passes unchanged in
    /// amplitude and phase (filtfilt squares a unit peak gain and cancels the phase), a
    /// 30 Hz one is attenuated by more than 30 dB.
    #[test]
    fn zero_phase_band_pass_keeps_the_band_and_its_phase() {
        let fs = 1000.0;
        let bp = Biquad::bandpass(3.0, std::f64::consts::SQRT_2, fs);
        let sine = |f: f64| -> Vec<f64> {
            (0..20_000)
                .map(|i| (std::f64::consts::TAU * f * i as f64 / fs).sin())
                .collect()
        };
        let mut x = sine(3.0);
        filtfilt(&[bp], &mut x);
        let orig = sine(3.0);
        // Away from the ends, where the forward and backward start-ups have died out.
        let mid = 5000..15_000;
        let err = mid
            .clone()
            .map(|i| (x[i] - orig[i]).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-3, "largest deviation {err}");
        let mut y = sine(30.0);
        filtfilt(&[bp], &mut y);
        let peak = mid.map(|i| y[i].abs()).fold(0.0, f64::max);
        assert!(
            20.0 * peak.log10() < -30.0,
            "30 Hz at {} dB",
            20.0 * peak.log10()
        );
    }
}
