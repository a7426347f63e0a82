//! The full nonlinear model of SPEC §3 and its fixed-step simulation.
//!
//! [`Plant`] holds the parameters in the form the right-hand side needs and evaluates the
//! state derivative with the algebraic loop between `F_z` and `ż_t` solved exactly.
//! [`Simulator`] integrates it with classical RK4 on an internal step finer than the output
//! interval. The design serves three callers:
//! - identification runs many simulations in parallel: a `Plant` is a small `Copy` value,
//!   a `Simulator` only borrows, and nothing is allocated per step;
//! - multiple shooting restarts on a window: [`Simulator::run`] starts from any state and time;
//! - a sampled-data controller closes the loop: [`Simulator::advance_hold`] integrates over one
//!   control period with the torque held (zero-order hold).

use crate::dual::{Dual, Scalar};
use crate::error::{ModelError, Result};
use crate::params::Params;
use crate::surface::Surface;

/// Standard gravity, m/s².
pub const G: f64 = 9.80665;

/// Speed scale of the smooth sign `sgn_ε(V) = tanh(V / ε)` (SPEC §3, completion 3).
pub const SIGN_EPS: f64 = 0.05;

pub use crate::state::{NSTATE, STATE_NAMES, STATE_UNITS, State, idx};

/// A uniform time grid: `n` instants `t0, t0 + dt, …`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid {
    pub t0: f64,
    pub dt: f64,
    pub n: usize,
}

/// Algebraic quantities at one instant, for outputs and plots.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Aux {
    /// Motor torque applied, Nm.
    pub t_m: f64,
    /// Slip speed `r ω_w − V`, m/s.
    pub slip: f64,
    /// Wheel load, N.
    pub f_z: f64,
    /// Sand resistance, N.
    pub f_d: f64,
    /// Steady-state traction for the present slip, N.
    pub f_ss: f64,
    /// Drive-shaft torque, Nm.
    pub t_d: f64,
    /// Surface height under the tire, m.
    pub h: f64,
    /// Body acceleration, upward positive (`−v̇_m2`), m/s².
    pub a_body: f64,
    /// Tire acceleration, upward positive (`−z̈_t`), m/s².
    pub a_tire: f64,
}

/// Names and units of the [`Aux`] columns, in field order.
pub const AUX_NAMES: [(&str, &str); 9] = [
    ("t_m", "Nm"),
    ("slip", "m/s"),
    ("f_z", "N"),
    ("f_d", "N"),
    ("f_ss", "N"),
    ("t_d", "Nm"),
    ("h", "m"),
    ("a_body", "m/s^2"),
    ("a_tire", "m/s^2"),
];

impl Aux {
    /// The fields in [`AUX_NAMES`] order.
    pub fn to_array(&self) -> [f64; 9] {
        [
            self.t_m,
            self.slip,
            self.f_z,
            self.f_d,
            self.f_ss,
            self.t_d,
            self.h,
            self.a_body,
            self.a_tire,
        ]
    }
}

/// The parameters in the form the right-hand side needs: reciprocals and products are
/// computed once here so that an evaluation does no division it can avoid.
#[derive(Debug, Clone, Copy)]
pub struct Plant {
    params: Params,
    inv_jm: f64,
    inv_2jw: f64,
    inv_m: f64,
    inv_m2: f64,
    inv_n: f64,
    inv_tau: f64,
    inv_kt: f64,
    kd: f64,
    cd: f64,
    r: f64,
    k1: f64,
    c1: f64,
    mu: f64,
    mu_p: f64,
    k_slip: f64,
    c0: f64,
    a0: f64,
    a1: f64,
    e0: f64,
    /// Static axle load `(m_1 + m_2) g`.
    static_load: f64,
    /// `r b f_0`: resistance per metre of sinkage.
    drag_per_sinkage: f64,
}

/// The derivative and the algebraic quantities of one evaluation, generic over the scalar
/// ([`Scalar`]: `f64` for simulation, a dual number for exact Jacobians in identification).
#[derive(Debug, Clone, Copy)]
pub struct Eval<T> {
    pub dx: [T; NSTATE],
    pub slip: T,
    pub f_z: T,
    pub f_d: T,
    pub f_ss: T,
    pub t_d: T,
    pub h: T,
    /// `e_0 |V|`, the inverse sinkage time constant.
    pub e: T,
    /// `c_0 s + z_0 − z_t`, the sinkage error that `ż_t` relaxes.
    pub sink_err: T,
}

impl Plant {
    /// Prepares a plant. The parameters are assumed validated ([`Params::validate`]).
    pub fn new(params: &Params) -> Plant {
        let v = &params.vehicle;
        let s = &params.sand;
        Plant {
            params: *params,
            inv_jm: 1.0 / v.motor_inertia,
            inv_2jw: 1.0 / (2.0 * v.wheel_inertia),
            inv_m: 1.0 / v.mass,
            inv_m2: 1.0 / v.sprung_mass,
            inv_n: 1.0 / v.gear_ratio,
            inv_tau: 1.0 / s.tau_kt,
            inv_kt: 1.0 / v.traction_slope,
            kd: v.shaft_stiffness,
            cd: v.shaft_damping,
            r: v.tire_radius,
            k1: v.spring_rate,
            c1: v.damper_rate,
            mu: v.rolling_coefficient,
            mu_p: v.peak_traction,
            k_slip: s.k_slip,
            c0: s.c0,
            a0: s.a0,
            a1: s.a1,
            e0: s.e0,
            static_load: (v.unsprung_mass + v.sprung_mass) * G,
            drag_per_sinkage: v.tire_radius * v.tire_width * s.f0,
        }
    }

    pub fn params(&self) -> &Params {
        &self.params
    }

    /// Static axle load `(m_1 + m_2) g`, N.
    pub fn static_load(&self) -> f64 {
        self.static_load
    }

    /// The smooth traction law of SPEC §3 (completion 2): steady-state traction for slip `s`
    /// at wheel load `f_z`, and its slope `∂F_ss/∂s` (exact, through a dual number, from the
    /// one law in `Plant::traction_t`).
    #[inline]
    pub fn traction(&self, slip: f64, f_z: f64) -> (f64, f64) {
        let d = self.traction_t(Dual::<1>::var(slip, 0), Dual::cst(f_z));
        (d.v, d.d[0])
    }

    /// The steady-state traction, generic over the scalar.
    #[inline(always)]
    fn traction_t<T: Scalar>(&self, slip: T, f_z: T) -> T {
        // A lifted wheel (F_z ≤ 0) has no peak traction; the floor keeps s_k away from zero.
        let f_max = f_z.max_f(0.0) * self.mu_p;
        let s_k = (f_max * self.inv_kt).max_f(1e-9);
        (slip * self.k_slip) + (f_max - s_k * self.k_slip) * (slip / s_k).tanh()
    }

    #[inline(always)]
    fn eval(&self, x: &State, t_m: f64, surface: &Surface) -> Eval<f64> {
        let (h, _) = surface.eval(x[idx::X]);
        self.eval_t(x, t_m, h)
    }

    /// The right-hand side of SPEC §3 for surface height `h` under the tire, generic over
    /// the scalar so that one set of equations gives both values and exact Jacobians.
    #[inline(always)]
    pub fn eval_t<T: Scalar>(&self, x: &[T; NSTATE], t_m: T, h: T) -> Eval<T> {
        use idx::*;
        let v = x[V];
        let slip = x[OMEGA_W] * self.r - v;
        // SPEC writes e_0 V; |V| keeps the sinkage relaxing (not diverging) when the vehicle
        // rolls backwards and is the same for every forward run.
        let e = v.abs() * self.e0;
        let k = e * self.c1;
        let z_t = x[Z_T];
        // The algebraic loop F_z ↔ ż_t is linear, so it is solved exactly (SPEC §3).
        let f_z = (T::cst(self.static_load) + x[V_M2] * self.c1 + (x[Z_M2] - z_t) * self.k1
            - k * (slip * self.c0 + self.a1 + h - z_t))
            / (T::cst(1.0) + k * self.a0);
        let z0 = f_z * self.a0 + self.a1 + h;
        let sink_err = slip * self.c0 + z0 - z_t;
        let z_t_dot = e * sink_err;
        let f_ss = self.traction_t(slip, f_z);
        let f_d = f_z * self.mu + z_t.max_f(0.0) * self.drag_per_sinkage;
        let twist_rate = x[OMEGA_M] * self.inv_n - x[OMEGA_W];
        // The shaft damping c_d is SPEC §3 completion 1: it stands for the existing shaft
        // vibration control; c_d = 0 is the paper's model exactly.
        let t_d = x[THETA_D] * self.kd + twist_rate * self.cd;
        let f = x[F];
        let dx = [
            (t_m - t_d * self.inv_n) * self.inv_jm,
            (t_d - f * self.r) * self.inv_2jw,
            (f - f_d * (v / SIGN_EPS).tanh()) * self.inv_m,
            twist_rate,
            (f_ss - f) * self.inv_tau,
            z_t_dot,
            x[V_M2],
            ((z_t_dot - x[V_M2]) * self.c1 + (z_t - x[Z_M2]) * self.k1) * self.inv_m2,
            v,
        ];
        Eval {
            dx,
            slip,
            f_z,
            f_d,
            f_ss,
            t_d,
            h,
            e,
            sink_err,
        }
    }

    /// The tire acceleration, upward positive (`−z̈_t`), from an evaluation at state `x`
    /// and the rate `h_dot` at which the surface height under the tire changes.
    ///
    /// z̈_t follows from differentiating ż_t = e (c_0 s + a_0 F_z + a_1 + h − z_t); F_z
    /// depends on z̈_t through the damper, a linear loop solved like the one in `eval_t`.
    #[inline(always)]
    pub fn a_tire_t<T: Scalar>(&self, x: &[T; NSTATE], ev: &Eval<T>, h_dot: T) -> T {
        use idx::*;
        let dx = &ev.dx;
        let v = x[V];
        let slip_dot = dx[OMEGA_W] * self.r - dx[V];
        let sign = if v.re() >= 0.0 { 1.0 } else { -1.0 };
        let e_dot = dx[V] * (self.e0 * sign);
        let z_t_dot = dx[Z_T];
        let num = e_dot * ev.sink_err
            + ev.e
                * (slip_dot * self.c0
                    + dx[V_M2] * (self.a0 * self.c1)
                    + (x[V_M2] - z_t_dot) * (self.a0 * self.k1)
                    + h_dot
                    - z_t_dot);
        -(num / (T::cst(1.0) + ev.e * self.a0 * self.c1))
    }

    /// The state derivative for motor torque `t_m` on `surface`.
    #[inline]
    pub fn derivative(&self, x: &State, t_m: f64, surface: &Surface) -> State {
        self.eval(x, t_m, surface).dx
    }

    /// The algebraic outputs at one instant, including both accelerations.
    pub fn outputs(&self, x: &State, t_m: f64, surface: &Surface) -> Aux {
        self.outputs_of(x, t_m, &self.eval(x, t_m, surface), surface)
    }

    /// [`Plant::outputs`] from an evaluation already made at that state, so that the
    /// integrator can reuse it as the first RK4 stage.
    #[inline(always)]
    fn outputs_of(&self, x: &State, t_m: f64, ev: &Eval<f64>, surface: &Surface) -> Aux {
        let (_, dh_dx) = surface.eval(x[idx::X]);
        Aux {
            t_m,
            slip: ev.slip,
            f_z: ev.f_z,
            f_d: ev.f_d,
            f_ss: ev.f_ss,
            t_d: ev.t_d,
            h: ev.h,
            a_body: -ev.dx[idx::V_M2],
            a_tire: self.a_tire_t(x, ev, dh_dx * x[idx::V]),
        }
    }

    /// The initial state of a run (SPEC §3): speeds as measured, shaft twist and traction at
    /// their quasi-static values for torque `t_m`, sinkage and body at the static sinkage
    /// `z_0` (with surface height `h0`), body at rest.
    ///
    /// Quasi-static means the whole driveline accelerating together: with the reflected
    /// inertias lumped into an equivalent mass, `a = (T_m N / r − F_d) / M_eq`, the traction
    /// is what accelerates the vehicle against the resistance and the shaft carries that
    /// plus what accelerates the wheels.
    pub fn initial_state(&self, omega_m: f64, omega_w: f64, v: f64, t_m: f64, h0: f64) -> State {
        let p = &self.params.vehicle;
        let z0 = self.a0 * self.static_load + self.a1 + h0;
        let f_d =
            (self.mu * self.static_load + self.drag_per_sinkage * z0.max(0.0)) * tanh(v / SIGN_EPS);
        let n = p.gear_ratio;
        let r = p.tire_radius;
        let m_eq = p.mass + (2.0 * p.wheel_inertia + p.motor_inertia * n * n) / (r * r);
        let a = (t_m * n / r - f_d) / m_eq;
        let f = p.mass * a + f_d;
        let t_d = r * f + 2.0 * p.wheel_inertia * a / r;
        let mut x = [0.0; NSTATE];
        x[idx::OMEGA_M] = omega_m;
        x[idx::OMEGA_W] = omega_w;
        x[idx::V] = v;
        x[idx::THETA_D] = t_d / self.kd;
        x[idx::F] = f;
        x[idx::Z_T] = z0;
        x[idx::Z_M2] = z0;
        x
    }
}

impl Plant {
    /// The quasi-static state that belongs to measured speeds mid-run: the traction at its
    /// steady-state value for the measured slip, the shaft carrying it, sinkage and body at
    /// the steady sinkage `c_0 s + a_0 F_z + a_1` (static load), body at rest. Unlike
    /// [`Plant::initial_state`], which assumes the start of a run, this keeps the slip
    /// sinkage, so that a window started while the wheel slips does not begin with a jump of
    /// the body.
    pub fn window_state(&self, omega_m: f64, omega_w: f64, v: f64) -> State {
        let slip = self.r * omega_w - v;
        let (f, _) = self.traction(slip, self.static_load);
        let z = self.c0 * slip + self.a0 * self.static_load + self.a1;
        let mut x = [0.0; NSTATE];
        x[idx::OMEGA_M] = omega_m;
        x[idx::OMEGA_W] = omega_w;
        x[idx::V] = v;
        x[idx::THETA_D] = self.r * f / self.kd;
        x[idx::F] = f;
        x[idx::Z_T] = z;
        x[idx::Z_M2] = z;
        x
    }

    /// [`Plant::initial_state`] for a vehicle rolling at `v` m/s without slip: the wheel at
    /// `v / r` and the motor at `N v / r`. Scenarios and tests start from this.
    pub fn rolling_state(&self, v: f64, t_m: f64, h0: f64) -> State {
        let p = &self.params.vehicle;
        let omega_w = v / p.tire_radius;
        self.initial_state(omega_w * p.gear_ratio, omega_w, v, t_m, h0)
    }
}

/// A motor-torque signal, Nm, as a function of time, s.
pub trait TorqueInput {
    fn torque(&self, t: f64) -> f64;
}

impl<F: Fn(f64) -> f64> TorqueInput for F {
    #[inline]
    fn torque(&self, t: f64) -> f64 {
        self(t)
    }
}

/// A uniformly sampled signal, linearly interpolated and held beyond its ends.
#[derive(Debug, Clone, PartialEq)]
pub struct Sampled {
    pub t0: f64,
    pub dt: f64,
    pub values: Vec<f64>,
}

impl Sampled {
    pub fn new(t0: f64, dt: f64, values: Vec<f64>) -> Result<Sampled> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ModelError::BadOption {
                name: "sample interval".into(),
                value: dt.to_string(),
                reason: "must be positive".into(),
            });
        }
        if values.is_empty() {
            return Err(ModelError::BadOption {
                name: "samples".into(),
                value: "[]".into(),
                reason: "a sampled signal needs at least one sample".into(),
            });
        }
        Ok(Sampled { t0, dt, values })
    }

    #[inline]
    pub fn at(&self, t: f64) -> f64 {
        let pos = (t - self.t0) / self.dt;
        let last = self.values.len() - 1;
        if pos <= 0.0 {
            return self.values[0];
        }
        let i = pos as usize;
        if i >= last {
            return self.values[last];
        }
        let w = pos - i as f64;
        self.values[i] + w * (self.values[i + 1] - self.values[i])
    }
}

impl TorqueInput for Sampled {
    #[inline]
    fn torque(&self, t: f64) -> f64 {
        self.at(t)
    }
}

/// A piecewise-linear signal through breakpoints `(t, value)`, held beyond its ends.
/// A step is two breakpoints at the same time.
#[derive(Debug, Clone, PartialEq)]
pub struct Piecewise {
    points: Vec<(f64, f64)>,
}

impl Piecewise {
    pub fn new(points: Vec<(f64, f64)>) -> Result<Piecewise> {
        let bad = |reason: &str| ModelError::BadOption {
            name: "torque points".into(),
            value: format!("{points:?}"),
            reason: reason.to_string(),
        };
        if points.is_empty() {
            return Err(bad("need at least one (t, value) point"));
        }
        if points.iter().any(|(t, v)| !t.is_finite() || !v.is_finite()) {
            return Err(bad("every time and value must be finite"));
        }
        if points.windows(2).any(|w| w[1].0 < w[0].0) {
            return Err(bad("times must not decrease"));
        }
        Ok(Piecewise { points })
    }

    pub fn at(&self, t: f64) -> f64 {
        let p = &self.points;
        // The last point at or before t; for two points at one time (a step) the later wins.
        let i = p.partition_point(|&(ti, _)| ti <= t);
        if i == 0 {
            return p[0].1;
        }
        if i == p.len() {
            return p[i - 1].1;
        }
        let (t0, v0) = p[i - 1];
        let (t1, v1) = p[i];
        v0 + (v1 - v0) * (t - t0) / (t1 - t0)
    }
}

impl TorqueInput for Piecewise {
    fn torque(&self, t: f64) -> f64 {
        self.at(t)
    }
}

/// A simulated trajectory at the output rate.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trajectory {
    pub t: Vec<f64>,
    pub x: Vec<State>,
    pub aux: Vec<Aux>,
}

/// Fixed-step RK4 integration of a [`Plant`] on a [`Surface`].
#[derive(Debug, Clone, Copy)]
pub struct Simulator<'a> {
    plant: &'a Plant,
    surface: &'a Surface,
    max_step: f64,
}

/// Default internal integration step, s (SPEC §3, issue 2).
pub const DEFAULT_STEP: f64 = 5e-4;

impl<'a> Simulator<'a> {
    /// `max_step` is the largest internal step; the step used divides each interval exactly.
    pub fn new(plant: &'a Plant, surface: &'a Surface, max_step: f64) -> Result<Self> {
        if !(max_step.is_finite() && max_step > 0.0 && max_step <= 0.1) {
            return Err(ModelError::BadOption {
                name: "internal_step".into(),
                value: max_step.to_string(),
                reason: "must be in (0, 0.1] s".into(),
            });
        }
        Ok(Simulator {
            plant,
            surface,
            max_step,
        })
    }

    pub fn plant(&self) -> &Plant {
        self.plant
    }

    pub fn surface(&self) -> &Surface {
        self.surface
    }

    /// The number of internal steps that cover `interval` without exceeding the maximum step.
    fn substeps(&self, interval: f64) -> usize {
        ((interval / self.max_step) - 1e-9).ceil().max(1.0) as usize
    }

    #[inline(always)]
    fn rk4(&self, x: &State, h: f64, tq0: f64, tq_mid: f64, tq1: f64) -> State {
        let k1 = self.plant.derivative(x, tq0, self.surface);
        self.rk4_from(x, h, &k1, tq_mid, tq1)
    }

    /// One RK4 step whose first stage `k1` is already known.
    #[inline(always)]
    fn rk4_from(&self, x: &State, h: f64, k1: &State, tq_mid: f64, tq1: f64) -> State {
        let p = self.plant;
        let s = self.surface;
        let k2 = p.derivative(&axpy(x, 0.5 * h, k1), tq_mid, s);
        let k3 = p.derivative(&axpy(x, 0.5 * h, &k2), tq_mid, s);
        let k4 = p.derivative(&axpy(x, h, &k3), tq1, s);
        let mut out = *x;
        let h6 = h / 6.0;
        for i in 0..NSTATE {
            out[i] += h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
        }
        out
    }

    /// Advances `x` from time `t` over `duration` with the motor torque held at `t_m`
    /// (zero-order hold), as a sampled-data controller drives the plant.
    pub fn advance_hold(&self, x: &mut State, t: f64, duration: f64, t_m: f64) -> Result<()> {
        let n = self.substeps(duration);
        let h = duration / n as f64;
        for j in 0..n {
            *x = self.rk4(x, h, t_m, t_m, t_m);
            check_finite(x, t + (j + 1) as f64 * h)?;
        }
        Ok(())
    }

    /// Runs from state `x0` at time `t0`, calling `sink(t, state, aux)` at `n_out` output
    /// instants `t0, t0 + dt_out, …`. Returns the state at the last instant.
    /// The torque is sampled from `input` at every RK4 stage.
    pub fn run<I, S>(&self, input: &I, x0: State, grid: Grid, mut sink: S) -> Result<State>
    where
        I: TorqueInput + ?Sized,
        S: FnMut(f64, &State, &Aux),
    {
        let Grid {
            t0,
            dt: dt_out,
            n: n_out,
        } = grid;
        if !(dt_out.is_finite() && dt_out > 0.0) {
            return Err(ModelError::BadOption {
                name: "output interval".into(),
                value: dt_out.to_string(),
                reason: "must be positive".into(),
            });
        }
        check_finite(&x0, t0)?;
        let n_sub = self.substeps(dt_out);
        let h = dt_out / n_sub as f64;
        let mut x = x0;
        for k in 0..n_out {
            let t = t0 + k as f64 * dt_out;
            let t_m = input.torque(t);
            // The evaluation behind the outputs is also the first RK4 stage of the next step.
            let ev = self.plant.eval(&x, t_m, self.surface);
            sink(t, &x, &self.plant.outputs_of(&x, t_m, &ev, self.surface));
            if k + 1 == n_out {
                break;
            }
            for j in 0..n_sub {
                let ts = t + j as f64 * h;
                let (mid, end) = (input.torque(ts + 0.5 * h), input.torque(ts + h));
                x = if j == 0 {
                    self.rk4_from(&x, h, &ev.dx, mid, end)
                } else {
                    self.rk4(&x, h, input.torque(ts), mid, end)
                };
                check_finite(&x, ts + h)?;
            }
        }
        Ok(x)
    }

    /// Runs as [`Simulator::run`] and collects the whole trajectory.
    pub fn simulate<I: TorqueInput + ?Sized>(
        &self,
        input: &I,
        x0: State,
        t0: f64,
        dt_out: f64,
        n_out: usize,
    ) -> Result<Trajectory> {
        let mut tr = Trajectory {
            t: Vec::with_capacity(n_out),
            x: Vec::with_capacity(n_out),
            aux: Vec::with_capacity(n_out),
        };
        let grid = Grid {
            t0,
            dt: dt_out,
            n: n_out,
        };
        self.run(input, x0, grid, |t, x, a| {
            tr.t.push(t);
            tr.x.push(*x);
            tr.aux.push(*a);
        })?;
        Ok(tr)
    }
}

pub use crate::dual::tanh;

#[inline(always)]
fn axpy(x: &State, a: f64, k: &State) -> State {
    let mut out = *x;
    for i in 0..NSTATE {
        out[i] += a * k[i];
    }
    out
}

#[inline]
fn check_finite(x: &State, t: f64) -> Result<()> {
    if x.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(ModelError::NonFinite { t, state: *x })
    }
}
