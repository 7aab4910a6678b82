//! The PMP of the via-point task: N = 2 phases, 8 parameters (paper section 4.1, Table A3).

use crate::planner::{self, AicoSettings, Plan, PlanError};
use crate::planner::{Phase, PhaseBoundary, ViaPointCost};
use crate::search::ParamSpace;
use crate::tasks::ViaPointTask;
use nalgebra::Vector2;

/// `θ = [d^[1], g^[1], r^[1] (2), h^[1], r^[2] (2), h^[2]]`, the paper's "8 = 2 + 3 + 3".
///
/// `d^[1]` is in seconds; the via-point's time index is `d^[1] / Δt` (so the hand-set
/// `d = 0.3` is the via-point at `x_30`); between whole indices its cost is shared by the
/// two neighbouring steps (see [`Phase::end`]). `g^[1]` is a position (the via-point's
/// velocity target is 0 and not learned). `r` and `h` are log10 precisions:
/// `R^[i] = diag(10^r^[i])`, `H^[i] = diag(10^h^[i])`. The second phase ends at T at the
/// task's target `[g_T, 0]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViaPointPmp {
    /// The parameter vector in the order of [`ViaPointPmp::NAMES`].
    pub theta: [f64; 8],
}

impl ViaPointPmp {
    /// Parameter names, as in policy files and CSV headers.
    pub const NAMES: [&'static str; 8] = [
        "d1",
        "g1",
        "log10_r1_pos",
        "log10_r1_vel",
        "log10_h1",
        "log10_r2_pos",
        "log10_r2_vel",
        "log10_h2",
    ];

    /// The search box of Table A3 (in log10 for r and h).
    pub fn space() -> ParamSpace {
        ParamSpace::new(
            &Self::NAMES,
            &[0.05, -2.0, 0.0, -6.0, -4.0, 0.0, -6.0, -4.0],
            &[0.4, 2.0, 6.0, 4.0, -2.0, 6.0, 4.0, -2.0],
        )
    }

    /// The hand-set row of the paper's Table 1 (`d = 0.3`, `g = -0.2`, `log r = [5, 0]`,
    /// `log h = log10(5e-3) ≈ -2.3`), with the second phase set to the extrinsic target
    /// weights (`log r = [5, 4]`, the same `h`).
    pub fn handset_optimal() -> Self {
        let h = 5e-3f64.log10();
        Self {
            theta: [0.3, -0.2, 5.0, 0.0, h, 5.0, 4.0, h],
        }
    }

    /// The parameters before learning: the via-point at the start state (paper section
    /// 3.5), every other parameter at the centre of its range.
    pub fn initial(task: &ViaPointTask) -> Self {
        let c = Self::space().centre();
        let mut theta = [0.0; 8];
        theta.copy_from_slice(&c);
        theta[1] = task.start;
        Self { theta }
    }

    /// From a parameter slice (length checked by the caller's [`ParamSpace`]).
    pub fn from_slice(theta: &[f64]) -> Self {
        let mut t = [0.0; 8];
        t.copy_from_slice(theta);
        Self { theta: t }
    }

    /// The via-point's time as a 1-based (fractional) time index: `d^[1] / Δt`, kept
    /// inside `[2, T - 1]`.
    pub fn via_index(&self, task: &ViaPointTask) -> f64 {
        (self.theta[0] / task.dt).clamp(2.0, (task.horizon - 1) as f64)
    }

    /// The intrinsic cost for `task`, with within-phase state weight `kappa`. The step
    /// that a fractional `d^[1]` falls in is shared between the two phases
    /// ([`PhaseBoundary::Blended`]), so that the cost is continuous in every parameter
    /// (the specs are silent on fractional times; rounding makes the cost jump by about
    /// 0.4 % near the optimum each time `d^[1]` crosses half a step).
    pub fn cost(&self, task: &ViaPointTask, kappa: f64) -> ViaPointCost<2, 1> {
        let t = &self.theta;
        ViaPointCost {
            phases: vec![
                Phase::from_log10(
                    self.via_index(task) - 1.0,
                    Vector2::new(t[1], 0.0),
                    &t[2..4],
                    &t[4..5],
                ),
                Phase::from_log10(
                    (task.horizon - 1) as f64,
                    Vector2::new(task.target, 0.0),
                    &t[5..7],
                    &t[7..8],
                ),
            ],
            kappa,
            boundary: PhaseBoundary::Blended,
        }
    }

    /// Parameters to controller: plans the intrinsic cost with AICO on the task's plant.
    pub fn plan(
        &self,
        task: &ViaPointTask,
        kappa: f64,
        settings: &AicoSettings,
    ) -> Result<Plan<2, 1>, PlanError> {
        let cost = self.cost(task, kappa);
        planner::plan(
            &task.plant(),
            &cost,
            &cost.straight_line(&task.start_state()),
            settings,
        )
    }
}
