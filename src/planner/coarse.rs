//! Coarse to fine: a first plan on a grid `f` times coarser in time, whose controller,
//! rolled out on the fine model, is the fine plan's first linearisation point.
//!
//! From a start the model cannot follow (the pushed robot held still) most sweeps of a
//! plan are spent finding a trajectory that does not fall; on the coarse grid a sweep
//! costs `1/f` of a fine one, and the fine plan then only refines (README, "Speed").

use super::{LinearFeedback, StageCost, StageQuad};
use crate::dynamics::Dynamics;
use nalgebra::SVector;

/// A fine-grid cost seen on the coarse grid: coarse step `j` holds its state and control
/// over fine steps `f j .. f j + f − 1` (cut at the fine horizon's last control step),
/// and pays their costs; the last coarse state pays the fine final cost.
#[derive(Clone, Debug, PartialEq)]
pub struct Coarsened<C> {
    /// The fine-grid cost.
    pub inner: C,
    /// The coarsening factor `f` (≥ 1).
    pub factor: usize,
    /// The fine horizon's number of control steps, `T − 1`.
    pub fine_steps: usize,
}

impl<C> Coarsened<C> {
    /// The coarse horizon (states) for the fine one of `fine_steps + 1` states.
    pub fn horizon(&self) -> usize {
        self.fine_steps.div_ceil(self.factor) + 1
    }

    fn fine(&self, k: usize) -> std::ops::Range<usize> {
        self.factor * k..(self.factor * (k + 1)).min(self.fine_steps)
    }
}

impl<const NX: usize, const NU: usize, C: StageCost<NX, NU>> StageCost<NX, NU> for Coarsened<C> {
    fn cost(&self, k: usize, x: &SVector<f64, NX>, u: Option<&SVector<f64, NU>>) -> f64 {
        match u {
            None => self.inner.cost(self.fine_steps, x, None),
            Some(_) => self.fine(k).map(|i| self.inner.cost(i, x, u)).sum(),
        }
    }

    fn lower_bound(&self) -> f64 {
        let b = self.inner.lower_bound();
        if b >= 0.0 { 0.0 } else { f64::NEG_INFINITY }
    }

    fn quadratise(
        &self,
        k: usize,
        x: &SVector<f64, NX>,
        u: Option<&SVector<f64, NU>>,
    ) -> StageQuad<NX, NU> {
        match u {
            None => self.inner.quadratise(self.fine_steps, x, None),
            Some(_) => {
                let mut q = StageQuad::zero();
                for i in self.fine(k) {
                    q.add_scaled(1.0, &self.inner.quadratise(i, x, u));
                }
                q
            }
        }
    }
}

/// The fine linearisation point from a coarse plan (`mean`, `controls`, `controller` on
/// the grid of `factor`): the coarse feedback rolled out on the fine `model` from `x1`,
/// `u_i = clamp(ū_j + K_j (x_i − x̄(i)))` with `j = ⌊i / f⌋` and `x̄` the coarse mean
/// interpolated linearly in time. Fills `xs` (T states) and `us` (T − 1 controls).
#[allow(clippy::too_many_arguments)]
pub fn refine<D, const NX: usize, const NU: usize>(
    model: &D,
    x1: &SVector<f64, NX>,
    factor: usize,
    mean: &[SVector<f64, NX>],
    controls: &[SVector<f64, NU>],
    controller: &LinearFeedback<NX, NU>,
    clamp: impl Fn(SVector<f64, NU>) -> SVector<f64, NU>,
    xs: &mut [SVector<f64, NX>],
    us: &mut [SVector<f64, NU>],
) where
    D: Dynamics<NX, NU> + ?Sized,
{
    let last = controls.len() - 1;
    let mut x = *x1;
    for (i, u_i) in us.iter_mut().enumerate() {
        let j = (i / factor).min(last);
        let s = ((i - j * factor) as f64 / factor as f64).min(1.0);
        let reference = mean[j] * (1.0 - s) + mean[j + 1] * s;
        let u = clamp(controls[j] + controller.gains[j] * (x - reference));
        xs[i] = x;
        *u_i = u;
        x = model.step_at(i, &x, &u);
    }
    xs[us.len()] = x;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::{Phase, ViaPointCost};
    use nalgebra::{Vector1, Vector2};

    #[test]
    fn a_coarsened_cost_pays_every_fine_step_it_holds() {
        // Running costs of 7 fine steps (T = 8) on a grid of 3: coarse steps hold fine
        // steps 0-2, 3-5 and 6; the coarse final state pays the fine final cost.
        let cost = ViaPointCost::<2, 1> {
            phases: vec![Phase {
                end: 7.0,
                target: Vector2::new(1.0, 0.0),
                precision: Vector2::new(3.0, 0.5),
                control: Vector1::new(0.25),
            }],
            kappa: 0.4,
            boundary: Default::default(),
        };
        let c = Coarsened {
            inner: cost.clone(),
            factor: 3,
            fine_steps: 7,
        };
        assert_eq!(c.horizon(), 4);
        let (x, u) = (Vector2::new(0.3, -0.2), Vector1::new(0.7));
        let held = |k: usize| {
            let fine: f64 = c.fine(k).map(|i| cost.cost(i, &x, Some(&u))).sum();
            (fine, c.cost(k, &x, Some(&u)))
        };
        for k in 0..3 {
            let (fine, coarse) = held(k);
            assert!((fine - coarse).abs() < 1e-12 && fine > 0.0);
        }
        assert_eq!(c.fine(2).len(), 1);
        assert_eq!(c.cost(3, &x, None), cost.cost(7, &x, None));
        // The quadratic model sums as the cost does: at the same (x, u) both agree.
        let q = c.quadratise(1, &x, Some(&u));
        let model_value = (x.transpose() * q.r_mat * x)[0] - 2.0 * q.r_vec.dot(&x)
            + (u.transpose() * q.h_mat * u)[0]
            - 2.0 * q.h_vec.dot(&u);
        let direct: f64 = c
            .fine(1)
            .map(|i| {
                let p = cost.quadratise(i, &x, Some(&u));
                (x.transpose() * p.r_mat * x)[0] - 2.0 * p.r_vec.dot(&x)
                    + (u.transpose() * p.h_mat * u)[0]
                    - 2.0 * p.h_vec.dot(&u)
            })
            .sum();
        assert!((model_value - direct).abs() < 1e-12);
    }
}
