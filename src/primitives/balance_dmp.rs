//! The DMP of the balancing task (paper section 4.2, appendix A, Table A4): one
//! transformation system per joint with K = 10 weights, `α_s = 1, α_z = 5, β_z = 5, τ = 1`,
//! and the PD gains of eq. 7 per joint:
//! `θ = [w_arm (10), w_hip (10), w_knee (10), w_ankle (10), k_pos (4), k_vel (4)]`, 48
//! parameters with Table A2's bounds (`w ∈ [-100, 100]`, `k ∈ [0, 100]`).
//!
//! Each joint's DMP runs from the joint's start angle to its goal (the arm's start and
//! target, upright for the rest; Pastor's formulation moves both, which is how the DMP
//! generalises to new arm starts and targets). The desired trajectory is tracked by
//! eq. 7, `q̈_des = k_pos (y - q) + k_vel (ẏ - q̇)`, and torque-limited inverse dynamics
//! with the known model ([`super::inverse_dynamics`]).

use super::inverse_dynamics::{Method, limited_torques};
use super::{Dmp, DmpConstants, LinearForcing, Primitive};
use crate::dynamics::{Controller, FourLink};
use crate::planner::PlanError;
use crate::search::ParamSpace;
use crate::tasks::balance::{BalanceTask, JOINTS, State, Torques};
use nalgebra::Vector4;

/// The balancing DMP primitive.
#[derive(Clone, Debug, PartialEq)]
pub struct BalanceDmp {
    /// The DMP of Table A4 over the task's horizon (the same basis for every joint).
    pub dmp: Dmp,
    /// How the torque-limited inverse dynamics are solved.
    pub inverse: Method,
}

impl BalanceDmp {
    /// The DMP of Table A4 for `task`, exact torque-limited inverse dynamics.
    pub fn new(task: &BalanceTask) -> Self {
        Self {
            dmp: Dmp::new(DmpConstants::balance(), task.dt, task.horizon),
            inverse: Method::BoxLeastSquares,
        }
    }

    fn basis(&self) -> usize {
        self.dmp.constants.basis
    }

    /// The parameter names.
    pub fn names(&self) -> Vec<String> {
        let mut n: Vec<String> = JOINTS
            .iter()
            .flat_map(|j| (1..=self.basis()).map(move |i| format!("w{i}_{j}")))
            .collect();
        n.extend(JOINTS.iter().map(|j| format!("k_pos_{j}")));
        n.extend(JOINTS.iter().map(|j| format!("k_vel_{j}")));
        n
    }

    /// The desired trajectory `(y, ẏ)` per joint at every state, the forcing term at
    /// step `t` weighted by `weights(t)` (all joints' weights, joint after joint).
    pub fn desired<'a>(
        &self,
        task: &BalanceTask,
        weights: &dyn Fn(usize) -> &'a [f64],
    ) -> (Vec<[f64; 4]>, Vec<[f64; 4]>) {
        let k = self.basis();
        let start = task.start_state();
        let goal = task.rest_state();
        let mut y = vec![[0.0; 4]; task.horizon];
        let mut yd = vec![[0.0; 4]; task.horizon];
        for j in 0..4 {
            let (pos, vel) = self
                .dmp
                .rollout_with(start[j], goal[j], |t| &weights(t)[j * k..(j + 1) * k]);
            for t in 0..task.horizon {
                y[t][j] = pos[t];
                yd[t][j] = vel[t];
            }
        }
        (y, yd)
    }

    /// The controller of parameters `theta`: their desired trajectory, tracked.
    pub fn tracking_of(&self, theta: &[f64], task: &BalanceTask) -> DmpTracking {
        let w = &theta[..4 * self.basis()];
        self.tracking(theta, self.desired(task, &|_| w), task)
    }

    /// The tracking controller of a desired trajectory with the gains at the end of `theta`.
    pub fn tracking(
        &self,
        theta: &[f64],
        desired: (Vec<[f64; 4]>, Vec<[f64; 4]>),
        task: &BalanceTask,
    ) -> DmpTracking {
        let g = 4 * self.basis();
        DmpTracking {
            y: desired.0,
            yd: desired.1,
            k_pos: Vector4::from_fn(|j, _| theta[g + j]),
            k_vel: Vector4::from_fn(|j, _| theta[g + 4 + j]),
            robot: task.robot.clone(),
            limits: Torques::from(task.torque_limits),
            inverse: self.inverse,
        }
    }
}

/// A DMP's desired trajectory tracked by eq. 7 and torque-limited inverse dynamics.
#[derive(Clone, Debug)]
pub struct DmpTracking {
    /// Desired angles at every state.
    pub y: Vec<[f64; 4]>,
    /// Desired velocities at every state.
    pub yd: Vec<[f64; 4]>,
    /// `k_pos` per joint.
    pub k_pos: Vector4<f64>,
    /// `k_vel` per joint.
    pub k_vel: Vector4<f64>,
    /// The known model used for inverse dynamics.
    pub robot: FourLink,
    /// The torque limits.
    pub limits: Torques,
    /// How the inverse dynamics are solved.
    pub inverse: Method,
}

impl DmpTracking {
    /// The desired accelerations of eq. 7 at step `k`.
    pub fn desired_acceleration(&self, k: usize, x: &State) -> Vector4<f64> {
        let t = k.min(self.y.len() - 1);
        Vector4::from_fn(|j, _| {
            self.k_pos[j] * (self.y[t][j] - x[j]) + self.k_vel[j] * (self.yd[t][j] - x[4 + j])
        })
    }
}

/// How well torque-limited inverse dynamics meet the desired accelerations along a
/// trajectory: per method, the mean acceleration error `‖q̈ − q̈_des‖` (rad/s²).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct InverseDynamicsErrors {
    /// The exact box-constrained least squares.
    pub box_least_squares: f64,
    /// The paper's 25 projected gradient steps.
    pub gradient: f64,
    /// Clipping the unconstrained solution.
    pub clip: f64,
    /// The fraction of steps at which a limit binds (the unconstrained torques exceed one).
    pub binding: f64,
    /// Steps measured.
    pub steps: usize,
}

impl DmpTracking {
    /// The acceleration errors of every method at the states the trajectories visit
    /// (state `k` of each is met at step `k`), averaged over all their steps.
    pub fn inverse_dynamics_errors<'a>(
        &self,
        trajectories: impl IntoIterator<Item = &'a [State]>,
    ) -> InverseDynamicsErrors {
        use super::inverse_dynamics::acceleration_error;
        let (mut e, mut binding, mut n) = ([0.0; 3], 0usize, 0usize);
        for states in trajectories {
            for (k, x) in states.iter().take(self.y.len() - 1).enumerate() {
                let q = [x[0], x[1], x[2], x[3]];
                let qd = [x[4], x[5], x[6], x[7]];
                let m = self.robot.mass(&q);
                let bias = Vector4::from(self.robot.bias_torques(&q, &qd));
                let a = self.desired_acceleration(k, x);
                let Some(m_inv) = m.try_inverse() else {
                    continue;
                };
                n += 1;
                let u_star = m * a + bias;
                if (0..4).any(|j| u_star[j].abs() > self.limits[j]) {
                    binding += 1;
                }
                for (i, method) in [Method::BoxLeastSquares, Method::Gradient, Method::Clip]
                    .into_iter()
                    .enumerate()
                {
                    let u = limited_torques(&m, &bias, &a, &self.limits, method);
                    e[i] += acceleration_error(&m_inv, &bias, &a, &u);
                }
            }
        }
        let d = n.max(1) as f64;
        InverseDynamicsErrors {
            box_least_squares: e[0] / d,
            gradient: e[1] / d,
            clip: e[2] / d,
            binding: binding as f64 / d,
            steps: n,
        }
    }
}

impl Controller<8, 4> for DmpTracking {
    fn control(&self, k: usize, x: &State) -> Torques {
        let q = [x[0], x[1], x[2], x[3]];
        let qd = [x[4], x[5], x[6], x[7]];
        let m = self.robot.mass(&q);
        let bias = Vector4::from(self.robot.bias_torques(&q, &qd));
        limited_torques(
            &m,
            &bias,
            &self.desired_acceleration(k, x),
            &self.limits,
            self.inverse,
        )
    }
    fn memoryless(&self) -> bool {
        true
    }
}

impl Primitive<BalanceTask, 8, 4> for BalanceDmp {
    fn space(&self, _task: &BalanceTask) -> ParamSpace {
        let names = self.names();
        let refs: Vec<&str> = names.iter().map(|s| s.as_str()).collect();
        let w = 4 * self.basis();
        let mut lo = vec![-100.0; w];
        let mut hi = vec![100.0; w];
        lo.extend([0.0; 8]);
        hi.extend([100.0; 8]);
        ParamSpace::new(&refs, &lo, &hi)
    }

    /// No forcing term (the desired trajectory goes straight to the goal), the gains at
    /// the centre of their range.
    fn initial(&self, _task: &BalanceTask) -> Vec<f64> {
        let mut theta = vec![0.0; 4 * self.basis()];
        theta.extend([50.0; 8]);
        theta
    }

    fn controller(
        &self,
        theta: &[f64],
        task: &BalanceTask,
    ) -> Result<Box<dyn Controller<8, 4>>, PlanError> {
        Ok(Box::new(self.tracking_of(theta, task)))
    }
}

impl LinearForcing<BalanceTask, 8, 4> for BalanceDmp {
    fn dmp(&self) -> &Dmp {
        &self.dmp
    }

    fn weights(&self) -> usize {
        4 * self.basis()
    }

    fn controller_with<'a>(
        &self,
        theta: &[f64],
        weights: &dyn Fn(usize) -> &'a [f64],
        task: &BalanceTask,
    ) -> Box<dyn Controller<8, 4>> {
        Box::new(self.tracking(theta, self.desired(task, weights), task))
    }
}
