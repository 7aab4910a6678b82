//! Movement primitives: a parameter vector becomes a controller.
//!
//! The PMP's parameters define an intrinsic cost (paper eq. 2-4) that a planner turns into
//! a feedback controller. The task-specific parameterisations (which numbers are learned,
//! their bounds) live with the tasks; this module holds the generic cost itself.

pub mod pmp;

pub use pmp::{Phase, ViaPointCost};
pub mod via_point_pmp;

pub use via_point_pmp::ViaPointPmp;
