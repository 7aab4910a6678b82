//! The balancing task (paper section 4.2; `shared/spec/balance.md`): the 4-link robot is
//! pushed while standing upright and must keep its balance within torque limits.
//!
//! - The push: a horizontal impulse `F` at the torso's centre of mass sets the joint
//!   velocities of the first state `x_1` (the spec explains why not at the shoulder).
//! - The plant: RK4 with 4 sub-steps of 2.5 ms per 10 ms control step, the torque held
//!   over the step; the applied torque is the command plus `N(0, σ²)` noise, then clipped
//!   to the limits.
//! - Falling: the robot has fallen when a joint leaves its valid range; `t_s` is the last
//!   time index at which it has not, and the roll-out stops there.
//! - The extrinsic cost (paper eq. 6):
//!   `C = 20 (t_s - T)² + (x_{t_s} - x_r)' R_E (x_{t_s} - x_r) + Σ_{t ≤ t_s} u_t' H_E u_t`,
//!   on the applied torques.

use super::{Controller, CostBreakdown, Rollout, Task};
use crate::dynamics::{Dynamics, FourLink, LANES, Rk4, StepJacobian};
use crate::rng::Rng;
use nalgebra::{SVector, Vector4};
use serde::{Deserialize, Serialize};

/// The labels of the balancing cost's components.
pub const COST_LABELS: [&str; 3] = ["falling", "final_state", "control"];
/// Joint names in state order.
pub const JOINTS: [&str; 4] = ["arm", "hip", "knee", "ankle"];

/// The state of the robot: `[arm, hip, knee, ankle]` angles, then their velocities.
pub type State = SVector<f64, 8>;
/// The four joint torques.
pub type Torques = Vector4<f64>;

/// The balancing task's settings; the defaults are the paper's and the spec's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BalanceTask {
    /// The robot.
    pub robot: FourLink,
    /// Control step (s).
    pub dt: f64,
    /// Number of states T.
    pub horizon: usize,
    /// RK4 sub-steps of the simulator per control step.
    pub substeps: usize,
    /// RK4 sub-steps of the planner's model per control step.
    pub planner_substeps: usize,
    /// The push (N s): positive pushes the body backwards (towards -x).
    pub force: f64,
    /// Where the push acts, along the torso from the hip (m): its centre of mass.
    pub push_height: f64,
    /// The arm's angle before the push.
    pub arm_start: f64,
    /// The arm's angle in the rest state `x_r` (the final target).
    pub arm_target: f64,
    /// Torque limits (N m), in state order.
    pub torque_limits: [f64; 4],
    /// Standard deviation of the torque noise (N m).
    pub noise: f64,
    /// Valid joint ranges (rad), in state order: leaving one is a fall.
    pub valid: [[f64; 2]; 4],
    /// Weight of the falling term (20).
    pub w_fall: f64,
    /// R_E on the angles (1e3).
    pub r_angle: f64,
    /// R_E on the velocities (10).
    pub r_velocity: f64,
    /// H_E (5e-6).
    pub h_control: f64,
    /// The stiffness of the planner's joint-limit pull (see the PMP's `constrained`); 0, the
    /// default, leaves the joint ranges to learning. Measured (20 runs of 2000 episodes,
    /// seed 1): with the PMP's `JOINT_LIMIT_STIFFNESS` CMA-ES learns plans that swing the arm up to
    /// the planner's bound just inside -3.14, and the noise carries it over: every run's
    /// learned policy fell in 1-38 % of 100 noisy roll-outs (mean cost 3.6e5), where
    /// without the pull the learned policies keep balance.
    pub joint_limit_stiffness: f64,
    /// A second, unexpected push during the movement: `[time (s), F (N s)]`, at the same
    /// point as the first, on the posture of that moment (issue 12; none by default).
    pub second_push: Option<[f64; 2]>,
}

impl Default for BalanceTask {
    fn default() -> Self {
        Self {
            robot: FourLink::default(),
            dt: 0.01,
            horizon: 500,
            substeps: 4,
            planner_substeps: 1,
            force: 25.0,
            push_height: 0.332,
            arm_start: 0.0,
            arm_target: 0.0,
            torque_limits: [250.0, 500.0, 500.0, 70.0],
            noise: 10.0,
            // The spec's ranges (3.14 as written there, not π).
            #[allow(clippy::approx_constant)]
            valid: [[-3.14, 3.14], [-2.0, 2.0], [-2.0, 2.0], [-0.6, 0.6]],
            w_fall: 20.0,
            r_angle: 1e3,
            r_velocity: 10.0,
            h_control: 5e-6,
            joint_limit_stiffness: 0.0,
            second_push: None,
        }
    }
}

/// One roll-out of the balancing task.
pub type BalanceRollout = Rollout<8, 4>;

impl BalanceTask {
    /// The simulator: RK4 with `substeps` sub-steps.
    pub fn plant(&self) -> Rk4<FourLink> {
        Rk4 {
            plant: self.robot.clone(),
            dt: self.dt,
            substeps: self.substeps,
            jacobian: StepJacobian::Exact,
        }
    }

    /// The planner's model of the plant: RK4 with `planner_substeps` sub-steps and exact
    /// step Jacobians (frozen ones stop the planner short of the optimum).
    pub fn planning_model(&self) -> Rk4<FourLink> {
        Rk4 {
            plant: self.robot.clone(),
            dt: self.dt,
            substeps: self.planner_substeps,
            jacobian: StepJacobian::Exact,
        }
    }

    /// Checks the settings, naming the first that is off.
    pub fn validate(&self) -> Result<(), String> {
        let [lo, hi] = self.valid[0];
        for (name, a) in [
            ("arm start", self.arm_start),
            ("arm target", self.arm_target),
        ] {
            if !(a > lo && a < hi) {
                return Err(format!(
                    "{name} {} is outside the arm's valid range ({lo}, {hi}): no posture reaches it",
                    crate::text::show(a)
                ));
            }
        }
        if !(0.0..=1e6).contains(&self.noise) {
            return Err(format!(
                "noise must be a number in [0, 1e6] N m, not {:e}",
                self.noise
            ));
        }
        if !(0.0..=1e6).contains(&self.joint_limit_stiffness) {
            return Err(format!(
                "joint_limit_stiffness must be a number in [0, 1e6], not {:e}",
                self.joint_limit_stiffness
            ));
        }
        if let Some([t, f]) = self.second_push
            && !(t > 0.0
                && t < (self.horizon - 1) as f64 * self.dt
                && f.is_finite()
                && f.abs() <= 1e3)
        {
            return Err(format!(
                "the second push must come inside the movement with at most 1000 N s, not {} s, {} N s",
                crate::text::show(t),
                crate::text::show(f)
            ));
        }
        if !self.force.is_finite() || self.force.abs() > 1e3 {
            return Err(format!(
                "force must be a finite number of at most 1000 N s, not {:e}",
                self.force
            ));
        }
        for (j, [lo, hi]) in self.valid.iter().enumerate() {
            if !(lo.is_finite() && hi.is_finite() && *lo < 0.0 && *hi > 0.0) {
                return Err(format!(
                    "the {} joint's valid range [{lo}, {hi}] must contain the upright angle 0",
                    JOINTS[j]
                ));
            }
        }
        if self.horizon < 3 || self.substeps == 0 || self.planner_substeps == 0 {
            return Err("horizon must be >= 3 and sub-steps >= 1".into());
        }
        Ok(())
    }

    /// The state right after the push, `x_1`.
    pub fn start_state(&self) -> State {
        let q = [self.arm_start, 0.0, 0.0, 0.0];
        let qd = self
            .robot
            .impulse_response(&q, 2, self.push_height, self.force);
        State::from([q[0], 0.0, 0.0, 0.0, qd[0], qd[1], qd[2], qd[3]])
    }

    /// The rest state `x_r`: upright, the arm at its target, no motion.
    pub fn rest_state(&self) -> State {
        State::from([self.arm_target, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    }

    /// The task with the ankle's valid range set to `[-a, a]` (the spec's knob for the
    /// task's difficulty).
    pub fn with_ankle_range(mut self, a: f64) -> Self {
        self.valid[3] = [-a, a];
        self
    }

    /// Whether a state is outside the valid ranges.
    pub fn fallen(&self, x: &State) -> bool {
        (0..4).any(|j| !(x[j] >= self.valid[j][0] && x[j] <= self.valid[j][1]))
    }

    /// Clips torques to the limits.
    pub fn clip(&self, u: &Torques) -> Torques {
        Torques::from_fn(|j, _| u[j].clamp(-self.torque_limits[j], self.torque_limits[j]))
    }

    /// The largest `|u_j| / limit_j` over a sequence of torques (at most 1: within limits).
    pub fn torque_ratio(&self, controls: &[Torques]) -> f64 {
        controls
            .iter()
            .flat_map(|u| (0..4).map(move |j| u[j].abs() / self.torque_limits[j]))
            .fold(0.0, f64::max)
    }

    /// The extrinsic cost of a (possibly truncated) trajectory.
    pub fn cost(&self, states: &[State], applied: &[Torques], t_s: usize) -> CostBreakdown {
        let last = states[t_s - 1] - self.rest_state();
        let falling = self.w_fall * (t_s as f64 - self.horizon as f64).powi(2);
        let final_state: f64 = (0..4)
            .map(|j| self.r_angle * last[j].powi(2) + self.r_velocity * last[4 + j].powi(2))
            .sum();
        let control = self.h_control
            * applied
                .iter()
                .take(t_s)
                .map(|u| u.norm_squared())
                .sum::<f64>();
        CostBreakdown {
            labels: &COST_LABELS,
            values: vec![falling, final_state, control],
        }
    }
}

/// A roll-out under way (the one place its steps are defined, for [`Task::rollout`] and
/// [`Task::rollouts`]): the state, what it has recorded, whether it has fallen.
struct Running {
    x: State,
    k: usize,
    states: Vec<State>,
    controls: Vec<Torques>,
    commands: Vec<Torques>,
    fallen: bool,
}

impl Running {
    /// At the start state.
    fn start(task: &BalanceTask) -> Self {
        let x = task.start_state();
        let mut states = Vec::with_capacity(task.horizon);
        states.push(x);
        Self {
            x,
            k: 0,
            states,
            controls: Vec::with_capacity(task.horizon - 1),
            commands: Vec::with_capacity(task.horizon - 1),
            fallen: task.fallen(&x),
        }
    }

    /// Fallen, or at the horizon.
    fn done(&self, task: &BalanceTask) -> bool {
        self.fallen || self.k + 1 >= task.horizon
    }

    /// The torques applied over step `k`: the second push (if one is due) on the state,
    /// then the command plus noise (four normals from `rng`), clipped to the limits.
    fn torques(
        &mut self,
        task: &BalanceTask,
        controller: &dyn Controller<8, 4>,
        rng: &mut Rng,
    ) -> Torques {
        if let Some([t, f]) = task.second_push
            && self.k == ((t / task.dt).round() as usize).max(1)
        {
            let q = [self.x[0], self.x[1], self.x[2], self.x[3]];
            let dq = task.robot.impulse_response(&q, 2, task.push_height, f);
            for (j, d) in dq.iter().enumerate() {
                self.x[4 + j] += d;
            }
            *self.states.last_mut().expect("the start state") = self.x;
        }
        let noise = Torques::from_fn(|_, _| task.noise * rng.normal());
        let command = controller.control(self.k, &self.x);
        self.commands.push(command);
        task.clip(&(command + noise))
    }

    /// The plant's state after step `k` under `u`: recorded, or the fall.
    fn advance(&mut self, task: &BalanceTask, u: Torques, next: State) {
        self.controls.push(u);
        if task.fallen(&next) || !next.iter().all(|v| v.is_finite()) {
            self.fallen = true;
            return;
        }
        self.x = next;
        self.states.push(next);
        self.k += 1;
    }

    fn finish(self, task: &BalanceTask) -> BalanceRollout {
        let t_s = self.states.len();
        let cost = task.cost(&self.states, &self.controls, t_s);
        Rollout {
            states: self.states,
            controls: self.controls,
            commands: self.commands,
            fallen: self.fallen,
            t_s,
            cost,
        }
    }
}

impl Task<8, 4> for BalanceTask {
    fn horizon(&self) -> usize {
        self.horizon
    }

    fn dt(&self) -> f64 {
        self.dt
    }

    fn start_state(&self) -> State {
        BalanceTask::start_state(self)
    }

    fn cost_labels(&self) -> &'static [&'static str] {
        &COST_LABELS
    }

    fn validate(&self) -> Result<(), String> {
        BalanceTask::validate(self)
    }

    /// One roll-out: the controller gives the commanded torque at control step `k`
    /// (0-based); the noise is drawn from `rng`, four normals per step in time order.
    fn rollout(&self, controller: &dyn Controller<8, 4>, rng: &mut Rng) -> BalanceRollout {
        let plant = self.plant();
        let mut r = Running::start(self);
        while !r.done(self) {
            let u = r.torques(self, controller, rng);
            let next = plant.step(&r.x, &u);
            r.advance(self, u, next);
        }
        r.finish(self)
    }

    /// The roll-outs of a memoryless controller [`LANES`] at a time, each lane taking the
    /// next roll-out when its own ends: the same roll-outs as one at a time, the plant's
    /// steps computed side by side ([`Dynamics::step_lanes`]).
    fn rollouts(
        &self,
        controller: &dyn Controller<8, 4>,
        n: usize,
        noise: &dyn Fn(usize) -> Rng,
    ) -> Vec<BalanceRollout> {
        if n < 2 || !controller.memoryless() {
            return super::one_at_a_time(self, controller, n, noise);
        }
        let plant = self.plant();
        let mut out: Vec<Option<BalanceRollout>> = (0..n).map(|_| None).collect();
        let mut lanes: [Option<(usize, Running, Rng)>; LANES] = Default::default();
        let mut queued = 0;
        let start = self.start_state();
        let (mut xs, mut us) = ([start; LANES], [Torques::zeros(); LANES]);
        loop {
            for lane in lanes.iter_mut().filter(|l| l.is_none()) {
                while lane.is_none() && queued < n {
                    let r = Running::start(self);
                    if r.done(self) {
                        out[queued] = Some(r.finish(self));
                    } else {
                        *lane = Some((queued, r, noise(queued)));
                    }
                    queued += 1;
                }
            }
            if lanes.iter().all(Option::is_none) {
                break;
            }
            for (l, lane) in lanes.iter_mut().enumerate() {
                if let Some((_, r, rng)) = lane {
                    us[l] = r.torques(self, controller, rng);
                    xs[l] = r.x;
                }
            }
            let next = plant.step_lanes(&xs, &us);
            for (l, lane) in lanes.iter_mut().enumerate() {
                if let Some((_, r, _)) = lane {
                    r.advance(self, us[l], next[l]);
                    if r.done(self)
                        && let Some((i, r, _)) = lane.take()
                    {
                        out[i] = Some(r.finish(self));
                        // An idle lane steps the start state, not a fallen one that may
                        // grow without bound.
                        (xs[l], us[l]) = (start, Torques::zeros());
                    }
                }
            }
        }
        out.into_iter()
            .map(|r| r.expect("every roll-out ran to its end"))
            .collect()
    }

    /// A fall at the first step (a failed plan).
    fn failure_cost(&self) -> f64 {
        self.w_fall * ((self.horizon - 1) as f64).powi(2)
    }

    /// Each torque's cost at its step; the falling and final-state terms at `t_s`.
    fn add_cost_per_step(&self, r: &BalanceRollout, out: &mut [f64]) {
        for (t, u) in r.controls.iter().take(r.t_s).enumerate() {
            out[t] += self.h_control * u.norm_squared();
        }
        out[r.t_s - 1] += r.cost.values[0] + r.cost.values[1];
    }
}
