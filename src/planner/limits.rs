//! Control and joint limits for the planner: the known constraint cost `c_p` of paper
//! eq. 2 ("such as torque or joint limits"; section 3.5; Rückert and Neumann 2012).
//!
//! Around the nominal controls of the last sweep, every control component beyond its
//! limit gets a stiff quadratic pull towards the limit, `k (u_i - ±L_i)²`: a shifted,
//! sharper control prior that enters both message passes and the controller. The active
//! set is re-estimated at every sweep, as the rest of the cost is re-linearised. The
//! penalty is the planner's, not part of any extrinsic cost.

use super::{StageCost, StageQuad, penalised_bound};
use nalgebra::SVector;

/// A stage cost with control limits.
#[derive(Clone, Debug)]
pub struct ControlLimited<C, const NU: usize> {
    /// The cost without limits.
    pub inner: C,
    /// The symmetric limits `|u_i| <= L_i`.
    pub limits: SVector<f64, NU>,
    /// The stiffness `k` of the pull towards a violated limit.
    pub stiffness: f64,
}

impl<C, const NX: usize, const NU: usize> StageCost<NX, NU> for ControlLimited<C, NU>
where
    C: StageCost<NX, NU>,
{
    fn cost(&self, k: usize, x: &SVector<f64, NX>, u: Option<&SVector<f64, NU>>) -> f64 {
        let mut c = self.inner.cost(k, x, u);
        if let Some(u) = u {
            for i in 0..NU {
                let excess = (u[i].abs() - self.limits[i]).max(0.0);
                c += self.stiffness * excess * excess;
            }
        }
        c
    }

    fn lower_bound(&self) -> f64 {
        penalised_bound(self.inner.lower_bound(), self.stiffness >= 0.0)
    }

    fn quadratise(
        &self,
        k: usize,
        x: &SVector<f64, NX>,
        u: Option<&SVector<f64, NU>>,
    ) -> StageQuad<NX, NU> {
        let mut q = self.inner.quadratise(k, x, u);
        if let Some(u) = u {
            for i in 0..NU {
                if u[i].abs() > self.limits[i] {
                    q.h_mat[(i, i)] += self.stiffness;
                    q.h_vec[i] += self.stiffness * self.limits[i] * u[i].signum();
                }
            }
        }
        q
    }
}

/// A stage cost with joint (state) limits, the other known constraint of paper eq. 2:
/// every state component outside `[lo_i, hi_i]` at the point of linearisation gets a
/// stiff quadratic pull back to the bound, `k (x_i - bound)²`, on every step. Inside the
/// bounds the cost is the inner cost unchanged, so a plan that never leaves them is the
/// same with or without the limits. Unbounded components take infinite bounds.
#[derive(Clone, Debug)]
pub struct StateLimited<C, const NX: usize> {
    /// The cost without state limits.
    pub inner: C,
    /// Lower bounds.
    pub lo: SVector<f64, NX>,
    /// Upper bounds.
    pub hi: SVector<f64, NX>,
    /// The stiffness `k` of the pull back into the bounds.
    pub stiffness: f64,
}

impl<C, const NX: usize> StateLimited<C, NX> {
    /// The violated bound of component `i` at `x`, if any.
    #[inline]
    fn violated(&self, i: usize, x: &SVector<f64, NX>) -> Option<f64> {
        if x[i] < self.lo[i] {
            Some(self.lo[i])
        } else if x[i] > self.hi[i] {
            Some(self.hi[i])
        } else {
            None
        }
    }
}

impl<C, const NX: usize, const NU: usize> StageCost<NX, NU> for StateLimited<C, NX>
where
    C: StageCost<NX, NU>,
{
    fn cost(&self, k: usize, x: &SVector<f64, NX>, u: Option<&SVector<f64, NU>>) -> f64 {
        let mut c = self.inner.cost(k, x, u);
        for i in 0..NX {
            if let Some(b) = self.violated(i, x) {
                c += self.stiffness * (x[i] - b).powi(2);
            }
        }
        c
    }

    fn lower_bound(&self) -> f64 {
        penalised_bound(self.inner.lower_bound(), self.stiffness >= 0.0)
    }

    fn quadratise(
        &self,
        k: usize,
        x: &SVector<f64, NX>,
        u: Option<&SVector<f64, NU>>,
    ) -> StageQuad<NX, NU> {
        let mut q = self.inner.quadratise(k, x, u);
        for i in 0..NX {
            if let Some(b) = self.violated(i, x) {
                q.r_mat[(i, i)] += self.stiffness;
                q.r_vec[i] += self.stiffness * b;
            }
        }
        q
    }
}
