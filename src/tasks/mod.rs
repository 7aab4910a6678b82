//! Tasks: a plant, its start state, its noise and its extrinsic cost `C(τ)` (paper
//! section 2.2): one scalar per roll-out, whose labelled components become CSV columns.

pub mod balance;
pub mod via_point;

pub use balance::BalanceTask;
pub use via_point::ViaPointTask;

use nalgebra::SVector;

/// The extrinsic cost of one roll-out, split into labelled components.
#[derive(Clone, Debug, PartialEq)]
pub struct CostBreakdown<const N: usize> {
    /// The component names, in CSV column order.
    pub labels: [&'static str; N],
    /// The component values; their sum is the cost.
    pub values: [f64; N],
}

impl<const N: usize> CostBreakdown<N> {
    /// The total cost `C(τ)`.
    pub fn total(&self) -> f64 {
        self.values.iter().sum()
    }
}

/// One executed roll-out on the true plant.
#[derive(Clone, Debug)]
pub struct Rollout<const NX: usize, const NU: usize, const NC: usize> {
    /// States `x_1 .. x_T`.
    pub states: Vec<SVector<f64, NX>>,
    /// The applied controls (command plus noise) `u_1 .. u_{T-1}`.
    pub controls: Vec<SVector<f64, NU>>,
    /// The extrinsic cost.
    pub cost: CostBreakdown<NC>,
}
