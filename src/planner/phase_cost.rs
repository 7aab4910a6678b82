//! The PMP's intrinsic cost: N phases, each ending at a via-point (paper eq. 3-4).

use super::{StageCost, StageQuad};
use nalgebra::{SMatrix, SVector};

/// One phase of a PMP: it ends at time `end` (a 0-based state index, possibly
/// fractional) at the via-point `target`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Phase<const NX: usize, const NU: usize> {
    /// The via-point's time as a 0-based state index. A fractional time splits the
    /// via-point's state cost between the two neighbouring steps in proportion to their
    /// nearness (linear interpolation in time), which keeps the cost continuous in the
    /// learned duration `d`; at a whole index it is exactly the spec's convention.
    pub end: f64,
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
    /// The phase that contains state index `k` (the phase of the first via-point at or
    /// after it, rounded to whole steps), for the control cost and the running term.
    #[inline]
    fn phase_index(&self, k: usize) -> usize {
        self.phases
            .iter()
            .position(|p| k as f64 <= p.end.round())
            .unwrap_or(self.phases.len() - 1)
    }

    /// The quadratic state cost at step `k`: `Σ_i w_i (x - g^[i])' R^[i] (x - g^[i])` as
    /// `(diag precision, precision ∘ target)`, with via-point weights `max(0, 1 - |k - end_i|)`
    /// and the running weight κ for the phase containing `k`.
    #[inline]
    fn state_terms(&self, k: usize) -> (SVector<f64, NX>, SVector<f64, NX>) {
        let mut prec = SVector::<f64, NX>::zeros();
        let mut lin = SVector::<f64, NX>::zeros();
        if k == 0 {
            return (prec, lin);
        }
        let own = self.phase_index(k);
        for (i, p) in self.phases.iter().enumerate() {
            let mut w = (1.0 - (k as f64 - p.end).abs()).max(0.0);
            if i == own && w == 0.0 {
                w = self.kappa;
            }
            if w > 0.0 {
                let r = p.precision * w;
                prec += r;
                lin += r.component_mul(&p.target);
            }
        }
        (prec, lin)
    }

    /// The straight line through the start state and the via-points (paper section 3.5),
    /// the planner's initial linearisation trajectory.
    pub fn straight_line(&self, x1: &SVector<f64, NX>) -> Vec<SVector<f64, NX>> {
        let horizon = self.phases.last().map_or(1, |p| p.end.round() as usize + 1);
        let mut out = Vec::with_capacity(horizon);
        out.push(*x1);
        let (mut k0, mut x0) = (0usize, *x1);
        for p in &self.phases {
            let end = (p.end.round() as usize).max(k0 + 1).min(horizon - 1);
            for k in (k0 + 1)..=end {
                let s = (k - k0) as f64 / (end - k0) as f64;
                out.push(x0 + (p.target - x0) * s);
            }
            k0 = end;
            x0 = p.target;
        }
        out
    }
}

impl<const NX: usize, const NU: usize> StageCost<NX, NU> for ViaPointCost<NX, NU> {
    fn cost(&self, k: usize, x: &SVector<f64, NX>, u: Option<&SVector<f64, NU>>) -> f64 {
        // Σ w (x - g)' R (x - g) = x' P x - 2 l'x + Σ w g' R g.
        let own = &self.phases[self.phase_index(k)];
        let mut c = 0.0;
        if k > 0 {
            for p in &self.phases {
                let mut w = (1.0 - (k as f64 - p.end).abs()).max(0.0);
                if std::ptr::eq(p, own) && w == 0.0 {
                    w = self.kappa;
                }
                let e = x - p.target;
                c += w * e.component_mul(&e).dot(&p.precision);
            }
        }
        if let Some(u) = u {
            c += u.component_mul(u).dot(&own.control);
        }
        c
    }

    fn quadratise(
        &self,
        k: usize,
        _x: &SVector<f64, NX>,
        u: Option<&SVector<f64, NU>>,
    ) -> StageQuad<NX, NU> {
        let (prec, lin) = self.state_terms(k);
        let own = &self.phases[self.phase_index(k)];
        StageQuad {
            r_mat: SMatrix::from_diagonal(&prec),
            r_vec: lin,
            h_mat: if u.is_some() {
                SMatrix::from_diagonal(&own.control)
            } else {
                SMatrix::zeros()
            },
            h_vec: SVector::zeros(),
        }
    }
}
