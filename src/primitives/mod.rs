//! Movement primitives: a parameter vector becomes a controller.
//!
//! The PMP's parameters define an intrinsic cost (paper eq. 2-4) that a planner turns into
//! a feedback controller. The task-specific parameterisations (which numbers are learned,
//! their bounds) live with the tasks; this module holds the generic cost itself.

pub mod pmp;

pub use pmp::{Phase, ViaPointCost};
pub mod via_point_pmp;

pub use via_point_pmp::ViaPointPmp;
pub mod balance_pmp;
pub mod dmp;

pub use dmp::{CentreSpacing, Dmp, DmpConstants};
pub mod via_point_dmp;

pub use via_point_dmp::ViaPointDmp;

use crate::planner::{AicoSettings, LinearFeedback, PlanError};
use crate::tasks::ViaPointTask;

/// A via-point policy of either primitive: parameters that become a feedback controller.
#[derive(Clone, Debug, PartialEq)]
pub enum ViaPointPolicy {
    /// A PMP and its within-phase state weight κ: planned by AICO.
    Pmp {
        /// The parameters.
        params: ViaPointPmp,
        /// κ.
        kappa: f64,
    },
    /// A DMP tracked by its PD gains.
    Dmp(ViaPointDmp),
}

impl ViaPointPolicy {
    /// Parameters to controller for `task` (its start and target included, so that the
    /// same policy generalises: the PMP re-plans, the DMP moves its start and goal).
    pub fn controller(&self, task: &ViaPointTask) -> Result<LinearFeedback<2, 1>, PlanError> {
        match self {
            ViaPointPolicy::Pmp { params, kappa } => Ok(params
                .plan(task, *kappa, &AicoSettings::default())?
                .controller),
            ViaPointPolicy::Dmp(d) => Ok(d.controller(task, &ViaPointDmp::dmp(task), false)),
        }
    }

    /// The parameter vector.
    pub fn theta(&self) -> Vec<f64> {
        match self {
            ViaPointPolicy::Pmp { params, .. } => params.theta.to_vec(),
            ViaPointPolicy::Dmp(d) => d.theta.clone(),
        }
    }
}
pub use balance_pmp::{BalancePmp, InitialGuess, held_start};
