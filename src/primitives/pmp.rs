//! The PMP's intrinsic cost: N phases, each ending at a via-point (paper eq. 3-4).

use crate::planner::{StageCost, StageQuad};
use nalgebra::{SMatrix, SVector};

/// One phase of a PMP: it ends at state index `end` (0-based) at the via-point `target`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Phase<const NX: usize, const NU: usize> {
    /// The 0-based index of the phase's last state (the via-point's time).
    pub end: usize,
    /// The via-point `g^[i]`.
    pub target: SVector<f64, NX>,
    /// The diagonal of `R^[i]` (linear scale: `10^r^[i]`).
    pub precision: SVector<f64, NX>,
    /// The diagonal of `H^[i]` (linear scale: `10^h^[i]`).
    pub control: SVector<f64, NU>,
}

/// The N-phase via-point cost of paper eq. 3:
/// `l(x_t, u_t) = w_t (x_t - g^[i])' R^[i] (x_t - g^[i]) + u_t' H^[i] u_t` in phase i.
///
/// Convention (`shared/spec/via-point.md`): the state term has weight `w_t = 1` at the
/// phase's last step and `w_t = kappa` inside the phase. The paper's wording (weight 1
/// inside, 1/Δt at the end) does not reproduce its numbers; `kappa = 0` does. The
/// control of step t belongs to the phase that contains x_t; the start state `x_1` is
/// fixed and has no state cost.
#[derive(Clone, Debug, PartialEq)]
pub struct ViaPointCost<const NX: usize, const NU: usize> {
    /// The phases in time order; the last one ends at the horizon's last state.
    pub phases: Vec<Phase<NX, NU>>,
    /// The within-phase weight of the state term, relative to the via-point's.
    pub kappa: f64,
}

impl<const NX: usize, const NU: usize> ViaPointCost<NX, NU> {
    /// The phase that contains state index `k`, and the weight of its state term there.
    #[inline]
    fn phase(&self, k: usize) -> (&Phase<NX, NU>, f64) {
        let i = self
            .phases
            .iter()
            .position(|p| k <= p.end)
            .unwrap_or(self.phases.len() - 1);
        let p = &self.phases[i];
        let w = if k == 0 {
            0.0
        } else if k == p.end {
            1.0
        } else {
            self.kappa
        };
        (p, w)
    }

    /// The straight line through the start state and the via-points (paper section 3.5),
    /// the planner's initial linearisation trajectory.
    pub fn straight_line(&self, x1: &SVector<f64, NX>) -> Vec<SVector<f64, NX>> {
        let horizon = self.phases.last().map_or(1, |p| p.end + 1);
        let mut out = Vec::with_capacity(horizon);
        out.push(*x1);
        let (mut k0, mut x0) = (0usize, *x1);
        for p in &self.phases {
            for k in (k0 + 1)..=p.end {
                let s = (k - k0) as f64 / (p.end - k0) as f64;
                out.push(x0 + (p.target - x0) * s);
            }
            k0 = p.end;
            x0 = p.target;
        }
        out
    }
}

impl<const NX: usize, const NU: usize> StageCost<NX, NU> for ViaPointCost<NX, NU> {
    fn cost(&self, k: usize, x: &SVector<f64, NX>, u: Option<&SVector<f64, NU>>) -> f64 {
        let (p, w) = self.phase(k);
        let e = x - p.target;
        let mut c = w * e.component_mul(&e).dot(&p.precision);
        if let Some(u) = u {
            c += u.component_mul(u).dot(&p.control);
        }
        c
    }

    fn quadratise(
        &self,
        k: usize,
        _x: &SVector<f64, NX>,
        u: Option<&SVector<f64, NU>>,
    ) -> StageQuad<NX, NU> {
        let (p, w) = self.phase(k);
        let r = p.precision * w;
        StageQuad {
            r_mat: SMatrix::from_diagonal(&r),
            r_vec: r.component_mul(&p.target),
            h_mat: if u.is_some() {
                SMatrix::from_diagonal(&p.control)
            } else {
                SMatrix::zeros()
            },
            h_vec: SVector::zeros(),
        }
    }
}
