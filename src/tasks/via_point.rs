//! The 1-D via-point task (paper section 4.1; `shared/spec/via-point.md`).
//!
//! A 1 kg point mass, state `[φ, φ̇]`, control its acceleration, Δt = 10 ms, T = 50.
//! The applied control is the command plus `N(0, σ²)` noise; explicit Euler integration;
//! the extrinsic cost
//! `C = 1e4 (φ̇_T² + 10 (g_T - φ_T)²) + 1e5 (g_v - φ_30)² + 5e-3 Σ_t (u_t + ε_t)²`.

use super::{Controller, CostBreakdown, Rollout, Task};
use crate::dynamics::{Dynamics, Euler, LinearFeedback, PointMass};
use crate::rng::Rng;
use nalgebra::{Matrix2, Vector1, Vector2};
use serde::{Deserialize, Serialize};

/// The labels of the via-point cost's components.
pub const COST_LABELS: [&str; 3] = ["target", "via_point", "control"];

/// The via-point task's settings. The defaults are the paper's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ViaPointTask {
    /// Control step in seconds.
    pub dt: f64,
    /// Number of states T (controls: T - 1).
    pub horizon: usize,
    /// Start position φ_1 (the start velocity is 0).
    pub start: f64,
    /// Target position g_T (to be reached with zero velocity at T).
    pub target: f64,
    /// Via-point position g_v.
    pub via_point: f64,
    /// The 1-based time index of the via-point (the state after `via_index - 1` steps).
    pub via_index: usize,
    /// Weight of the final velocity term (1e4).
    pub w_target_velocity: f64,
    /// Weight of the final position term (1e4 · 10).
    pub w_target_position: f64,
    /// Weight of the via-point term (1e5).
    pub w_via_point: f64,
    /// Weight of the control term (5e-3), on the applied control.
    pub w_control: f64,
    /// Standard deviation σ of the control noise (20 in the paper; 0 for "no noise").
    pub noise: f64,
}

impl Default for ViaPointTask {
    fn default() -> Self {
        Self {
            dt: 0.01,
            horizon: 50,
            start: 0.0,
            target: 1.0,
            via_point: -0.2,
            via_index: 30,
            w_target_velocity: 1e4,
            w_target_position: 1e5,
            w_via_point: 1e5,
            w_control: 5e-3,
            noise: 20.0,
        }
    }
}

impl ViaPointTask {
    /// The valid range of start and target positions.
    pub const POSITION_RANGE: (f64, f64) = (-2.0, 2.0);

    /// The plant model: explicit Euler on the point mass.
    pub fn plant(&self) -> Euler<PointMass> {
        Euler {
            plant: PointMass::default(),
            dt: self.dt,
        }
    }

    /// The start state `x_1 = [φ_1, 0]`.
    pub fn start_state(&self) -> Vector2<f64> {
        Vector2::new(self.start, 0.0)
    }

    /// Checks the settings, naming the first that is off.
    pub fn validate(&self) -> Result<(), String> {
        let (lo, hi) = Self::POSITION_RANGE;
        if !(0.0..=1e6).contains(&self.noise) {
            return Err(format!(
                "noise must be a number in [0, 1e6], not {:e}",
                self.noise
            ));
        }
        for (name, v) in [("start", self.start), ("target", self.target)] {
            if !(v >= lo && v <= hi) {
                return Err(format!(
                    "{name} position {} is outside the task's valid range [{lo}, {hi}]",
                    crate::text::show(v)
                ));
            }
        }
        if self.horizon < 3 || self.via_index < 2 || self.via_index >= self.horizon {
            return Err(format!(
                "via_index {} must lie strictly inside the horizon 1..{}",
                self.via_index, self.horizon
            ));
        }
        if self.dt.is_nan() || self.dt <= 0.0 {
            return Err(format!("dt must be > 0, not {}", self.dt));
        }
        Ok(())
    }

    /// The extrinsic cost of a trajectory with applied controls, by component.
    pub fn cost(&self, states: &[Vector2<f64>], applied: &[Vector1<f64>]) -> CostBreakdown {
        let last = states[self.horizon - 1];
        let via = states[self.via_index - 1][0];
        let target = self.w_target_velocity * last[1].powi(2)
            + self.w_target_position * (self.target - last[0]).powi(2);
        let via_point = self.w_via_point * (self.via_point - via).powi(2);
        let control = self.w_control * applied.iter().map(|u| u[0] * u[0]).sum::<f64>();
        CostBreakdown {
            labels: &COST_LABELS,
            values: vec![target, via_point, control],
        }
    }

    /// The exact expected extrinsic cost of a linear feedback controller under the task's
    /// noise, by propagating the state mean and covariance (the plant is linear).
    pub fn expected_cost(&self, controller: &LinearFeedback<2, 1>) -> f64 {
        let lin = self.plant().linearise(&Vector2::zeros(), &Vector1::zeros());
        let (a, b) = (lin.a_mat, lin.b_mat);
        let var = self.noise * self.noise;
        let mut mean = self.start_state();
        let mut cov = Matrix2::zeros();
        let mut total = 0.0;
        for k in 0..self.horizon - 1 {
            if k == self.via_index - 1 {
                total += self.w_via_point * ((self.via_point - mean[0]).powi(2) + cov[(0, 0)]);
            }
            let (o, off) = (controller.gains[k], controller.offsets[k]);
            let u_mean = (o * mean + off)[0];
            let u_var = (o * cov * o.transpose())[(0, 0)] + var;
            total += self.w_control * (u_mean * u_mean + u_var);
            let acl = a + b * o;
            mean = acl * mean + b * off;
            cov = acl * cov * acl.transpose() + b * b.transpose() * var;
        }
        total += self.w_target_velocity * (mean[1].powi(2) + cov[(1, 1)])
            + self.w_target_position * ((self.target - mean[0]).powi(2) + cov[(0, 0)]);
        total
    }

    /// The exact position variance of the closed loop at every state `x_1 .. x_T`.
    pub fn closed_loop_variance(&self, controller: &LinearFeedback<2, 1>) -> Vec<f64> {
        let lin = self.plant().linearise(&Vector2::zeros(), &Vector1::zeros());
        let (a, b) = (lin.a_mat, lin.b_mat);
        let mut cov = Matrix2::zeros();
        let mut out = Vec::with_capacity(self.horizon);
        out.push(0.0);
        for k in 0..self.horizon - 1 {
            let acl = a + b * controller.gains[k];
            cov = acl * cov * acl.transpose() + b * b.transpose() * (self.noise * self.noise);
            out.push(cov[(0, 0)]);
        }
        out
    }
}

impl Task<2, 1> for ViaPointTask {
    fn horizon(&self) -> usize {
        self.horizon
    }

    fn dt(&self) -> f64 {
        self.dt
    }

    fn start_state(&self) -> Vector2<f64> {
        ViaPointTask::start_state(self)
    }

    fn cost_labels(&self) -> &'static [&'static str] {
        &COST_LABELS
    }

    fn validate(&self) -> Result<(), String> {
        ViaPointTask::validate(self)
    }

    /// One roll-out on the noisy plant; the noise is drawn from `rng`, one standard
    /// normal per control step in time order (so a given stream gives the same noise to
    /// every controller).
    fn rollout(&self, controller: &dyn Controller<2, 1>, rng: &mut Rng) -> Rollout<2, 1> {
        let plant = self.plant();
        let mut states = Vec::with_capacity(self.horizon);
        let mut controls = Vec::with_capacity(self.horizon - 1);
        let mut commands = Vec::with_capacity(self.horizon - 1);
        let mut x = self.start_state();
        states.push(x);
        for k in 0..self.horizon - 1 {
            let command = controller.control(k, &x);
            let u = command + Vector1::new(self.noise * rng.normal());
            x = plant.step(&x, &u);
            controls.push(u);
            commands.push(command);
            states.push(x);
        }
        let cost = self.cost(&states, &controls);
        Rollout {
            states,
            controls,
            commands,
            fallen: false,
            t_s: self.horizon,
            cost,
        }
    }

    /// The cost of a failed plan: far above any controller's (the spec's choice).
    fn failure_cost(&self) -> f64 {
        1e9
    }

    /// Each control's cost at its step, the via-point term at the via-point, the target
    /// terms at T.
    fn add_cost_per_step(&self, r: &Rollout<2, 1>, out: &mut [f64]) {
        for (t, u) in r.controls.iter().enumerate() {
            out[t] += self.w_control * u[0] * u[0];
        }
        out[self.via_index - 1] += r.cost.values[1];
        out[self.horizon - 1] += r.cost.values[0];
    }
}
