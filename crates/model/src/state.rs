//! The layout of the model's state vector: its indices, names and units (SPEC §3 order).
//! A module of its own so that errors can name states without depending on the simulator.

/// Number of states.
pub const NSTATE: usize = 9;

/// The state vector, SPEC §3 order: `ω_m, ω_w, V, θ_d, F, z_t, z_m2, v_m2, x`.
pub type State = [f64; NSTATE];

/// Indices into [`State`].
pub mod idx {
    pub const OMEGA_M: usize = 0;
    pub const OMEGA_W: usize = 1;
    pub const V: usize = 2;
    pub const THETA_D: usize = 3;
    pub const F: usize = 4;
    pub const Z_T: usize = 5;
    pub const Z_M2: usize = 6;
    pub const V_M2: usize = 7;
    pub const X: usize = 8;
}

/// Column names of the states, in [`State`] order, with SI units implied (SPEC §1).
pub const STATE_NAMES: [&str; NSTATE] = [
    "omega_m", "omega_w", "v", "theta_d", "f", "z_t", "z_m2", "v_m2", "x",
];

/// Units of the states, in [`State`] order.
pub const STATE_UNITS: [&str; NSTATE] = ["rad/s", "rad/s", "m/s", "rad", "N", "m", "m", "m/s", "m"];
