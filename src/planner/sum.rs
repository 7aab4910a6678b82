//! Costs compose: the weighted sum of several per-step costs is a per-step cost (as
//! Crocoddyl's `CostModelSum`). Summing PMPs' intrinsic costs makes one plan serve
//! several primitives at once (paper section 5: "a linear combination of cost functions,
//! which results in a non-linear combination of the policies").

use super::{StageCost, StageQuad};
use nalgebra::SVector;

/// `Σ_i w_i c_i`: the terms' costs and quadratic models, weighted and added.
#[derive(Clone, Debug, PartialEq)]
pub struct CostSum<C> {
    /// The terms, each with its weight (≥ 0).
    pub terms: Vec<(f64, C)>,
}

impl<const NX: usize, const NU: usize, C: StageCost<NX, NU>> StageCost<NX, NU> for CostSum<C> {
    fn cost(&self, k: usize, x: &SVector<f64, NX>, u: Option<&SVector<f64, NU>>) -> f64 {
        self.terms.iter().map(|(w, c)| w * c.cost(k, x, u)).sum()
    }

    fn lower_bound(&self) -> f64 {
        self.terms
            .iter()
            .map(|(w, c)| {
                if *w >= 0.0 {
                    w * c.lower_bound()
                } else {
                    f64::NEG_INFINITY
                }
            })
            .sum()
    }

    fn quadratise(
        &self,
        k: usize,
        x: &SVector<f64, NX>,
        u: Option<&SVector<f64, NU>>,
    ) -> StageQuad<NX, NU> {
        let mut q = StageQuad::zero();
        for (w, c) in &self.terms {
            q.add_scaled(*w, &c.quadratise(k, x, u));
        }
        q
    }
}

/// A cost seen from step `offset` on: step `k` of the shifted problem is step
/// `k + offset` of `inner` (re-planning the rest of a horizon from a later state).
#[derive(Clone, Debug, PartialEq)]
pub struct Shifted<C> {
    /// The whole horizon's cost.
    pub inner: C,
    /// The step the shifted problem starts at.
    pub offset: usize,
}

impl<const NX: usize, const NU: usize, C: StageCost<NX, NU>> StageCost<NX, NU> for Shifted<C> {
    fn cost(&self, k: usize, x: &SVector<f64, NX>, u: Option<&SVector<f64, NU>>) -> f64 {
        self.inner.cost(k + self.offset, x, u)
    }

    fn lower_bound(&self) -> f64 {
        self.inner.lower_bound()
    }

    fn quadratise(
        &self,
        k: usize,
        x: &SVector<f64, NX>,
        u: Option<&SVector<f64, NU>>,
    ) -> StageQuad<NX, NU> {
        self.inner.quadratise(k + self.offset, x, u)
    }
}
