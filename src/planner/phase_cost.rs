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

impl<const NX: usize, const NU: usize> Phase<NX, NU> {
    /// A phase from a PMP's parameters: the diagonals of `R^[i]` and `H^[i]` given as
    /// their log10, `r^[i]` and `h^[i]` (the search's scale, paper Table A3).
    pub fn from_log10(end: f64, target: SVector<f64, NX>, r: &[f64], h: &[f64]) -> Self {
        assert!(
            r.len() == NX && h.len() == NU,
            "a phase needs {NX} log10 precisions and {NU} log10 control costs"
        );
        Self {
            end,
            target,
            precision: SVector::from_fn(|i, _| 10f64.powf(r[i])),
            control: SVector::from_fn(|i, _| 10f64.powf(h[i])),
        }
    }
}

/// Which phase a step between two phases' via-points belongs to, for its control cost
/// and its running state term (the paper and the specs assume whole time indices).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PhaseBoundary {
    /// Step `k` belongs to the first phase whose `end` rounds to `k` or later: the cost
    /// jumps where a learned duration `d` crosses half a step (the balance study's
    /// results were made with this).
    #[default]
    Rounded,
    /// Step `k` belongs to phase `i` with the share `clamp(end_i + 1 − k, 0, 1)` of what
    /// the earlier phases left: at a fractional `end = n + f` step `n + 1` is split `f`
    /// and `1 − f` between the two phases, so that the whole cost is continuous in `d`;
    /// at a whole `end` (and κ ≤ 1) it is [`PhaseBoundary::Rounded`].
    Blended,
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
    /// How a step between two via-points is shared between their phases.
    pub boundary: PhaseBoundary,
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

    /// Phase `i`'s share of step `k` (its control cost and running term); the shares of
    /// one step sum to 1.
    #[inline]
    fn share(&self, i: usize, k: usize) -> f64 {
        match self.boundary {
            PhaseBoundary::Rounded => f64::from(u8::from(i == self.phase_index(k))),
            PhaseBoundary::Blended => {
                let own = |p: &Phase<NX, NU>| (p.end + 1.0 - k as f64).clamp(0.0, 1.0);
                let before: f64 = self.phases[..i].iter().map(own).fold(0.0, f64::max);
                let upto = if i + 1 == self.phases.len() {
                    1.0
                } else {
                    own(&self.phases[i]).max(before)
                };
                upto - before
            }
        }
    }

    /// The control precision at step `k`: `Σ_i share_i H^[i]`.
    #[inline]
    fn control(&self, k: usize) -> SVector<f64, NU> {
        match self.boundary {
            PhaseBoundary::Rounded => self.phases[self.phase_index(k)].control,
            PhaseBoundary::Blended => (0..self.phases.len())
                .map(|i| self.phases[i].control * self.share(i, k))
                .sum(),
        }
    }

    /// The weight of phase `i`'s state term at step `k`: its via-point weight
    /// `w = max(0, 1 - |k - end_i|)`, or else κ times its share of the step (blended:
    /// the larger of the two, continuous in `end_i`).
    #[inline]
    fn state_weight(&self, i: usize, k: usize) -> f64 {
        let w = (1.0 - (k as f64 - self.phases[i].end).abs()).max(0.0);
        match self.boundary {
            PhaseBoundary::Rounded if w > 0.0 => w,
            PhaseBoundary::Rounded => self.kappa * self.share(i, k),
            PhaseBoundary::Blended => w.max(self.kappa * self.share(i, k)),
        }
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
        for (i, p) in self.phases.iter().enumerate() {
            let w = self.state_weight(i, k);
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
        let mut c = 0.0;
        if k > 0 {
            for (i, p) in self.phases.iter().enumerate() {
                let e = x - p.target;
                c += self.state_weight(i, k) * e.component_mul(&e).dot(&p.precision);
            }
        }
        if let Some(u) = u {
            c += u.component_mul(u).dot(&self.control(k));
        }
        c
    }

    /// 0 when every precision and control cost is non-negative (a sum of squares).
    fn lower_bound(&self) -> f64 {
        let nonneg = self.phases.iter().all(|p| {
            p.precision
                .iter()
                .chain(p.control.iter())
                .all(|v| *v >= 0.0)
        }) && self.kappa >= 0.0;
        if nonneg { 0.0 } else { f64::NEG_INFINITY }
    }

    fn quadratise(
        &self,
        k: usize,
        _x: &SVector<f64, NX>,
        u: Option<&SVector<f64, NU>>,
    ) -> StageQuad<NX, NU> {
        let (prec, lin) = self.state_terms(k);
        StageQuad {
            r_mat: SMatrix::from_diagonal(&prec),
            r_vec: lin,
            h_mat: if u.is_some() {
                SMatrix::from_diagonal(&self.control(k))
            } else {
                SMatrix::zeros()
            },
            h_vec: SVector::zeros(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Vector1, Vector2};

    fn two_phases(end: f64, boundary: PhaseBoundary) -> ViaPointCost<2, 1> {
        ViaPointCost {
            phases: vec![
                Phase {
                    end,
                    target: Vector2::new(-0.2, 0.0),
                    precision: Vector2::new(1e5, 1.0),
                    control: Vector1::new(5e-3),
                },
                Phase {
                    end: 49.0,
                    target: Vector2::new(1.0, 0.0),
                    precision: Vector2::new(1e5, 1e4),
                    control: Vector1::new(2e-3),
                },
            ],
            kappa: 0.3,
            boundary,
        }
    }

    /// The whole cost of a fixed trajectory (x_k, u_k) under `cost`.
    fn total(cost: &ViaPointCost<2, 1>) -> f64 {
        (0..50)
            .map(|k| {
                let s = k as f64 / 49.0;
                let x = Vector2::new(s.sin(), s.cos());
                let u = Vector1::new(3.0 - 7.0 * s);
                cost.cost(k, &x, (k < 49).then_some(&u))
            })
            .sum()
    }

    #[test]
    fn blended_shares_sum_to_one_and_are_the_rounded_ones_at_whole_ends() {
        for end in [20.0, 20.25, 20.5, 20.75] {
            let c = two_phases(end, PhaseBoundary::Blended);
            let r = two_phases(end, PhaseBoundary::Rounded);
            for k in 0..50 {
                let shares = [c.share(0, k), c.share(1, k)];
                assert!((shares[0] + shares[1] - 1.0).abs() < 1e-15);
                assert!(shares.iter().all(|s| (0.0..=1.0).contains(s)));
                if end == 20.0 {
                    assert_eq!(shares, [r.share(0, k), r.share(1, k)]);
                    let (x, u) = (Vector2::new(0.3, -1.0), Vector1::new(2.0));
                    assert_eq!(c.cost(k, &x, Some(&u)), r.cost(k, &x, Some(&u)));
                }
            }
            // Step 21 is split f : 1 - f between the phases.
            assert!((c.share(0, 21) - (end - 20.0)).abs() < 1e-15);
        }
    }

    #[test]
    fn the_blended_cost_is_continuous_in_the_via_points_time_and_the_rounded_one_jumps() {
        let eps = 1e-7;
        let jump =
            |b| (total(&two_phases(20.5 + eps, b)) - total(&two_phases(20.5 - eps, b))).abs();
        let scale = total(&two_phases(20.5, PhaseBoundary::Blended));
        assert!(jump(PhaseBoundary::Blended) < 1e-5 * scale);
        assert!(jump(PhaseBoundary::Rounded) > 1e-3 * scale);
        // Across a whole step (where the via-point's own weight has its kink) as well.
        let at_whole = (total(&two_phases(21.0 + eps, PhaseBoundary::Blended))
            - total(&two_phases(21.0 - eps, PhaseBoundary::Blended)))
        .abs();
        assert!(at_whole < 1e-5 * scale);
    }
}
