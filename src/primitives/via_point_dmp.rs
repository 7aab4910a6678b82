//! The DMP of the via-point task: K = 10 weights and the PD gains of paper eq. 7,
//! `θ = [w_1 .. w_10, k_pos, k_vel]` (12 parameters, bounds of Table A2).
//!
//! On the point mass the commanded acceleration is the PD output
//! `u_t = k_pos (y_t - φ_t) + k_vel (ẏ_t - φ̇_t)`, so a DMP policy is itself a linear
//! feedback controller with `O_t = [-k_pos, -k_vel]` and `o_t = k_pos y_t + k_vel ẏ_t`:
//! the task's roll-outs, exact expected cost and variance apply to it unchanged.

use super::{Dmp, DmpConstants};
use crate::planner::LinearFeedback;
use crate::search::ParamSpace;
use crate::tasks::ViaPointTask;
use nalgebra::{Matrix1x2, Vector1};

/// A via-point DMP policy.
#[derive(Clone, Debug, PartialEq)]
pub struct ViaPointDmp {
    /// `[w_1 .. w_K, k_pos, k_vel]`.
    pub theta: Vec<f64>,
}

impl ViaPointDmp {
    /// The parameter box of Table A2 for `k` weights.
    pub fn space(k: usize) -> ParamSpace {
        let mut names: Vec<String> = (1..=k).map(|i| format!("w{i}")).collect();
        names.push("k_pos".into());
        names.push("k_vel".into());
        let refs: Vec<&str> = names.iter().map(|s| s.as_str()).collect();
        let mut lo = vec![-100.0; k];
        let mut hi = vec![100.0; k];
        lo.extend([0.0, 0.0]);
        hi.extend([100.0, 100.0]);
        ParamSpace::new(&refs, &lo, &hi)
    }

    /// Before learning: no forcing term, the gains at the centre of their range.
    pub fn initial(k: usize) -> Self {
        let mut theta = vec![0.0; k];
        theta.extend([50.0, 50.0]);
        Self { theta }
    }

    /// The DMP for this task (Table A1 constants).
    pub fn dmp(task: &ViaPointTask) -> Dmp {
        Dmp::new(DmpConstants::via_point(), task.dt, task.horizon)
    }

    /// The weights.
    pub fn weights(&self) -> &[f64] {
        &self.theta[..self.theta.len() - 2]
    }

    /// `(k_pos, k_vel)`.
    pub fn gains(&self) -> (f64, f64) {
        let n = self.theta.len();
        (self.theta[n - 2], self.theta[n - 1])
    }

    /// The PD tracking controller of a desired trajectory; with `feedforward` the
    /// desired acceleration `(ẏ_{t+1} - ẏ_t) / Δt` is added to the PD output.
    pub fn tracking(
        &self,
        desired: &(Vec<f64>, Vec<f64>),
        feedforward: bool,
        dt: f64,
    ) -> LinearFeedback<2, 1> {
        let (kp, kv) = self.gains();
        let steps = desired.0.len() - 1;
        LinearFeedback {
            gains: vec![Matrix1x2::new(-kp, -kv); steps],
            offsets: (0..steps)
                .map(|t| {
                    let ff = if feedforward {
                        (desired.1[t + 1] - desired.1[t]) / dt
                    } else {
                        0.0
                    };
                    Vector1::new(kp * desired.0[t] + kv * desired.1[t] + ff)
                })
                .collect(),
        }
    }

    /// Parameters to controller: integrate the DMP from the task's start to its target
    /// (Pastor's formulation moves both), then track it.
    pub fn controller(
        &self,
        task: &ViaPointTask,
        dmp: &Dmp,
        feedforward: bool,
    ) -> LinearFeedback<2, 1> {
        self.tracking(
            &dmp.rollout(task.start, task.target, self.weights()),
            feedforward,
            task.dt,
        )
    }
}
