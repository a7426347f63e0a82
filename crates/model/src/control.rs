//! The vibration controller of SPEC §5 (paper eqs 13–17) and its ECU form.
//!
//! Synthesis takes the eq (12) factors of `G_p` in the non-linear region, keeps the
//! low-frequency pair (eq 13), and builds three filters: the feedforward `G_r1/G_p1` (eq 15),
//! the band-pass `H` (eq 16) and the observer filter `H/G_p1` of the disturbance observer
//! (eq 17). Each is discretized at the control period by Tustin with pre-warping at `ω_p1`
//! and stored as `f32` biquads in direct form II transposed, which is what an ECU runs and
//! what the closed-loop simulation runs too.

use crate::error::{ModelError, Result};
use crate::linear::{Factored, Mode};
use crate::sim::{Grid, Simulator, State, TorqueInput, Trajectory};
use num_complex::Complex64;

/// A continuous second-order section `(n0 s² + n1 s + n2) / (s² + d1 s + d2)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnalogBiquad {
    pub num: [f64; 3],
    pub den: [f64; 3],
}

impl AnalogBiquad {
    pub fn response(&self, omega: f64) -> Complex64 {
        let s = Complex64::new(0.0, omega);
        let p = |c: &[f64; 3]| (c[0] * s + c[1]) * s + c[2];
        p(&self.num) / p(&self.den)
    }

    /// Tustin with pre-warping: `s = c (z − 1)/(z + 1)`, `c = ω_w / tan(ω_w T/2)`, so that
    /// the discrete response equals the continuous one exactly at `ω_w`.
    pub fn tustin(&self, ts: f64, warp: f64) -> DigitalBiquad {
        let c = warp / (warp * ts / 2.0).tan();
        let c2 = c * c;
        let map = |p: &[f64; 3]| {
            [
                p[0] * c2 + p[1] * c + p[2],
                2.0 * (p[2] - p[0] * c2),
                p[0] * c2 - p[1] * c + p[2],
            ]
        };
        let (b, a) = (map(&self.num), map(&self.den));
        DigitalBiquad {
            b: [b[0] / a[0], b[1] / a[0], b[2] / a[0]],
            a: [a[1] / a[0], a[2] / a[0]],
        }
    }
}

/// A discrete second-order section `(b0 + b1 z⁻¹ + b2 z⁻²) / (1 + a1 z⁻¹ + a2 z⁻²)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DigitalBiquad {
    pub b: [f64; 3],
    pub a: [f64; 2],
}

impl DigitalBiquad {
    /// The coefficients as the ECU stores them.
    pub fn to_f32(&self) -> BiquadF32 {
        BiquadF32 {
            b: self.b.map(|v| v as f32),
            a: self.a.map(|v| v as f32),
        }
    }
}

/// An `f32` biquad in direct form II transposed: the ECU's filter, state included.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BiquadF32 {
    pub b: [f32; 3],
    pub a: [f32; 2],
}

impl BiquadF32 {
    /// The response at `e^{jωT}` of exactly these coefficients.
    pub fn response(&self, omega: f64, ts: f64) -> Complex64 {
        let zi = Complex64::from_polar(1.0, -omega * ts);
        let b = self.b.map(f64::from);
        let a = self.a.map(f64::from);
        (b[0] + zi * (b[1] + zi * b[2])) / (1.0 + zi * (a[0] + zi * a[1]))
    }

    /// The poles' largest magnitude (the roots of `z² + a1 z + a2`).
    pub fn pole_radius(&self) -> f64 {
        let (a1, a2) = (f64::from(self.a[0]), f64::from(self.a[1]));
        let disc = a1 * a1 - 4.0 * a2;
        if disc >= 0.0 {
            let r = disc.sqrt();
            ((-a1 + r) / 2.0).abs().max(((-a1 - r) / 2.0).abs())
        } else {
            a2.sqrt()
        }
    }
}

/// The running state of one [`BiquadF32`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct BiquadState {
    z: [f32; 2],
}

impl BiquadState {
    /// The state a filter settles to under a constant input `x`, so that a controller
    /// switched on mid-run starts without a transient.
    pub fn steady(f: &BiquadF32, x: f32) -> BiquadState {
        let dc = (f.b[0] + f.b[1] + f.b[2]) / (1.0 + f.a[0] + f.a[1]);
        let y = dc * x;
        let z1 = f.b[2] * x - f.a[1] * y;
        BiquadState {
            z: [y - f.b[0] * x, z1],
        }
    }

    /// One sample through direct form II transposed, in `f32` as on the ECU.
    #[inline]
    pub fn step(&mut self, f: &BiquadF32, x: f32) -> f32 {
        let y = f.b[0] * x + self.z[0];
        self.z[0] = f.b[1] * x - f.a[0] * y + self.z[1];
        self.z[1] = f.b[2] * x - f.a[1] * y;
        y
    }
}

/// The controller's low-frequency plant, eq (13).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Gp1 {
    pub m_p1: f64,
    pub pole: Mode,
    pub zero: Mode,
}

/// Every continuous and discrete filter of one controller, before the checks.
#[derive(Debug, Clone, PartialEq)]
pub struct Design {
    pub gp1: Gp1,
    /// Band-pass gain of eq (16); 1 gives perfect zeroing.
    pub k: f64,
    /// Control period, s.
    pub ts: f64,
    /// `G_r1/G_p1`, eq (15).
    pub feedforward: (AnalogBiquad, BiquadF32),
    /// `H`, eq (16).
    pub band_pass: (AnalogBiquad, BiquadF32),
    /// `H/G_p1` as two sections in cascade.
    pub observer: [(AnalogBiquad, BiquadF32); 2],
}

/// Names of the filters, for messages and calibration files.
pub const FILTER_NAMES: [&str; 4] = ["feedforward", "band_pass", "observer_1", "observer_2"];

impl Design {
    /// Synthesizes the controller from the eq (12) factors of `G_p` (SPEC §5).
    pub fn new(f: &Factored, k: f64, ts: f64) -> Result<Design> {
        let bad = |name: &str, value: f64, reason: &str| ModelError::BadOption {
            name: name.to_string(),
            value: value.to_string(),
            reason: reason.to_string(),
        };
        if !(k.is_finite() && k > 0.0 && k <= 2.0) {
            return Err(bad("k", k, "the band-pass gain must be in (0, 2]"));
        }
        if !(ts.is_finite() && ts > 0.0 && ts <= 0.01) {
            return Err(bad("control period", ts, "must be in (0, 10 ms]"));
        }
        let (p1, z1) = (f.poles[0], f.zeros[0]);
        let degenerate = |reason: String| ModelError::Degenerate {
            what: "G_p1 (eq 13)".into(),
            reason,
        };
        for (what, m) in [("pole", p1), ("zero", z1)] {
            if !(m.omega.is_finite() && m.omega > 0.0 && m.zeta.is_finite() && m.zeta > 0.0) {
                return Err(degenerate(format!(
                    "the low-frequency {what} pair (ω = {}, ζ = {}) is not a stable second-order factor",
                    m.omega, m.zeta
                )));
            }
        }
        // The two pole pairs must be distinct, or eq (13) does not isolate a low-frequency mode.
        if (f.poles[1].omega - p1.omega).abs() < 0.05 * p1.omega {
            return Err(degenerate(format!(
                "the pole pairs at {:.3} Hz and {:.3} Hz are not separated",
                p1.freq_hz(),
                f.poles[1].freq_hz()
            )));
        }
        let wp = p1.omega;
        if wp * ts > 0.5 {
            return Err(bad(
                "control period",
                ts,
                "too long for the vibration frequency (ω_p1 T_s > 0.5)",
            ));
        }
        let gp1 = Gp1 {
            m_p1: f.m_p1(),
            pole: p1,
            zero: z1,
        };
        let damped = [1.0, 2.0 * wp, wp * wp];
        let ff = AnalogBiquad {
            num: p1.poly(),
            den: damped,
        };
        let h = AnalogBiquad {
            num: [0.0, 2.0 * k * wp, 0.0],
            den: damped,
        };
        let obs1 = AnalogBiquad {
            num: [2.0 * k * wp / gp1.m_p1, 0.0, 0.0],
            den: damped,
        };
        let obs2 = AnalogBiquad {
            num: p1.poly(),
            den: z1.poly(),
        };
        let d = |a: AnalogBiquad| (a, a.tustin(ts, wp).to_f32());
        Ok(Design {
            gp1,
            k,
            ts,
            feedforward: d(ff),
            band_pass: d(h),
            observer: [d(obs1), d(obs2)],
        })
    }

    /// The four filters in [`FILTER_NAMES`] order.
    pub fn filters(&self) -> [(AnalogBiquad, BiquadF32); 4] {
        [
            self.feedforward,
            self.band_pass,
            self.observer[0],
            self.observer[1],
        ]
    }

    /// The ECU coefficients alone.
    pub fn coefficients(&self) -> Coefficients {
        Coefficients {
            feedforward: self.feedforward.1,
            band_pass: self.band_pass.1,
            observer: [self.observer[0].1, self.observer[1].1],
        }
    }

    /// The checks of issue 5 before anything is written: every discrete filter finite and
    /// stable, its response within 1 % of the continuous one up to a quarter of the sampling
    /// frequency, and, with k = 1, |1 − H(e^{jω_p1 T_s})| below 1e-3.
    ///
    /// "Within 1 %" is measured against the filter's own peak gain: the band-pass and the
    /// observer go to zero at the ends of the band, where a relative error of a vanishing
    /// value says nothing about the filter.
    pub fn check(&self) -> Result<Checks> {
        let fail = |filter: &str, check: &str, detail: String| ModelError::CheckFailed {
            filter: filter.to_string(),
            check: check.to_string(),
            detail,
        };
        let mut worst = [0.0f64; 4];
        let mut radius = [0.0f64; 4];
        let n = 2000;
        let w_max = std::f64::consts::TAU * 0.25 / self.ts;
        let grid: Vec<f64> = (0..n)
            .map(|i| w_max * ((i + 1) as f64 / n as f64))
            .collect();
        for (i, ((analog, digital), name)) in self.filters().iter().zip(FILTER_NAMES).enumerate() {
            if digital.b.iter().chain(&digital.a).any(|c| !c.is_finite()) {
                return Err(fail(name, "finite coefficients", format!("{digital:?}")));
            }
            radius[i] = digital.pole_radius();
            if radius[i] >= 1.0 {
                return Err(fail(
                    name,
                    "stability",
                    format!("pole radius {:.9} ≥ 1", radius[i]),
                ));
            }
            let peak = grid
                .iter()
                .map(|&w| analog.response(w).norm())
                .fold(0.0, f64::max);
            for &w in &grid {
                let err = (digital.response(w, self.ts) - analog.response(w)).norm() / peak;
                worst[i] = worst[i].max(err);
            }
            if worst[i] > 0.01 {
                return Err(fail(
                    name,
                    "discrete vs continuous response",
                    format!("error {:.4} of the peak gain, over 1 %", worst[i]),
                ));
            }
        }
        let zeroing = (Complex64::new(1.0, 0.0)
            - self.band_pass.1.response(self.gp1.pole.omega, self.ts))
        .norm();
        if (self.k - 1.0).abs() < 1e-12 && zeroing >= 1e-3 {
            return Err(fail(
                "band_pass",
                "perfect zeroing",
                format!("|1 − H(e^(jω_p1 T_s))| = {zeroing:e} ≥ 1e-3"),
            ));
        }
        Ok(Checks {
            pole_radius: radius,
            response_error: worst,
            zeroing,
        })
    }
}

/// What [`Design::check`] measured, in [`FILTER_NAMES`] order.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Checks {
    pub pole_radius: [f64; 4],
    /// Largest |discrete − continuous| relative to the peak gain, up to fs/4.
    pub response_error: [f64; 4],
    /// |1 − H(e^{jω_p1 T_s})|.
    pub zeroing: f64,
}

/// The coefficients an ECU runs: what a calibration file carries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Coefficients {
    pub feedforward: BiquadF32,
    pub band_pass: BiquadF32,
    pub observer: [BiquadF32; 2],
}

/// The controller running at the control period: eq (15) feedforward and the eq (17)
/// disturbance observer, all in `f32`.
#[derive(Debug, Clone)]
pub struct Controller {
    c: Coefficients,
    ff: BiquadState,
    h: BiquadState,
    obs: [BiquadState; 2],
    prev_torque: f32,
}

impl Controller {
    /// A controller in the steady state of a constant torque request `t_req0` and a constant
    /// motor speed `omega_m0`: its first command is `t_req0`.
    pub fn new(c: Coefficients, t_req0: f64, omega_m0: f64) -> Controller {
        let (t0, w0) = (t_req0 as f32, omega_m0 as f32);
        let o1 = BiquadState::steady(&c.observer[0], w0);
        // The observer's first section blocks DC, so the second sees zero in steady state.
        let o2 = BiquadState::steady(&c.observer[1], 0.0);
        Controller {
            ff: BiquadState::steady(&c.feedforward, t0),
            h: BiquadState::steady(&c.band_pass, t0),
            obs: [o1, o2],
            prev_torque: t0,
            c,
        }
    }

    /// One control period: the torque request and the measured motor speed in, the motor
    /// torque command out. `T_m = T_ff − ([H/G_p1] ω_m − H T_m,prev)`; the `H T_m` branch
    /// uses the previous command because a causal ECU has no other.
    pub fn step(&mut self, torque_request: f64, motor_speed: f64) -> f64 {
        let c = &self.c;
        let t_ff = self.ff.step(&c.feedforward, torque_request as f32);
        let o1 = self.obs[0].step(&c.observer[0], motor_speed as f32);
        let from_speed = self.obs[1].step(&c.observer[1], o1);
        let from_torque = self.h.step(&c.band_pass, self.prev_torque);
        let t_m = t_ff - (from_speed - from_torque);
        self.prev_torque = t_m;
        f64::from(t_m)
    }
}

/// Runs the plant with the controller closed around it: at every control period the motor
/// speed is sampled, the controller computes the torque, and the plant integrates with that
/// torque held. Outputs are recorded at every control period (`grid.dt`), `grid.n` samples
/// from `grid.t0`.
/// With `controller = None` the request drives the plant directly (controller off), through
/// the same zero-order hold.
pub fn closed_loop<I: TorqueInput + ?Sized>(
    sim: &Simulator,
    request: &I,
    mut controller: Option<&mut Controller>,
    x0: State,
    grid: Grid,
) -> Result<(Trajectory, Vec<f64>)> {
    let Grid { t0, dt: ts, n } = grid;
    let mut tr = Trajectory {
        t: Vec::with_capacity(n),
        x: Vec::with_capacity(n),
        aux: Vec::with_capacity(n),
    };
    let mut requests = Vec::with_capacity(n);
    let mut x = x0;
    for k in 0..n {
        let t = t0 + k as f64 * ts;
        let req = request.torque(t);
        let t_m = match controller.as_deref_mut() {
            Some(c) => c.step(req, x[crate::sim::idx::OMEGA_M]),
            None => req,
        };
        tr.t.push(t);
        tr.x.push(x);
        tr.aux.push(sim.plant().outputs(&x, t_m, sim.surface()));
        requests.push(req);
        if k + 1 < n {
            sim.advance_hold(&mut x, t, ts, t_m)?;
        }
    }
    Ok((tr, requests))
}
