//! Short first: a first plan over the first `n` states of the horizon only, its last
//! state paying the final cost, whose plan (held still after its last state) is the
//! whole plan's first trajectory.
//!
//! From a start the model cannot follow, most sweeps of a plan search for a movement
//! within the torque limits (README, "Speed"); where that movement ends well before the
//! horizon does, the search costs a fraction of a sweep on the short horizon, and the
//! whole plan then only refines.

use super::{StageCost, StageQuad};
use nalgebra::SVector;

/// `inner` on a horizon cut to its first states: steps with a control cost as they do in
/// `inner`, and the last state of the cut horizon pays `inner`'s final cost, that of step
/// `last` (the whole horizon's last state).
#[derive(Clone, Debug, PartialEq)]
pub struct Truncated<C> {
    /// The whole horizon's cost.
    pub inner: C,
    /// The whole horizon's last step, `T − 1`.
    pub last: usize,
}

impl<const NX: usize, const NU: usize, C: StageCost<NX, NU>> StageCost<NX, NU> for Truncated<C> {
    fn cost(&self, k: usize, x: &SVector<f64, NX>, u: Option<&SVector<f64, NU>>) -> f64 {
        match u {
            None => self.inner.cost(self.last, x, None),
            Some(_) => self.inner.cost(k, x, u),
        }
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
        match u {
            None => self.inner.quadratise(self.last, x, None),
            Some(_) => self.inner.quadratise(k, x, u),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::{Phase, ViaPointCost};
    use nalgebra::{Vector1, Vector2};

    #[test]
    fn a_truncated_cost_is_the_inner_one_with_the_final_cost_brought_forward() {
        let cost = ViaPointCost::<2, 1> {
            phases: vec![
                Phase {
                    end: 3.0,
                    target: Vector2::new(0.5, 0.0),
                    precision: Vector2::new(2.0, 0.1),
                    control: Vector1::new(0.3),
                },
                Phase {
                    end: 9.0,
                    target: Vector2::new(1.0, 0.0),
                    precision: Vector2::new(5.0, 1.0),
                    control: Vector1::new(0.2),
                },
            ],
            kappa: 0.2,
            boundary: Default::default(),
        };
        let t = Truncated {
            inner: cost.clone(),
            last: 9,
        };
        let (x, u) = (Vector2::new(0.3, -0.2), Vector1::new(0.7));
        for k in 0..5 {
            assert_eq!(t.cost(k, &x, Some(&u)), cost.cost(k, &x, Some(&u)));
            assert_eq!(
                t.quadratise(k, &x, Some(&u)),
                cost.quadratise(k, &x, Some(&u))
            );
        }
        // The cut horizon's last state (here the fifth) pays the whole horizon's final cost.
        assert_eq!(t.cost(4, &x, None), cost.cost(9, &x, None));
        assert_eq!(t.quadratise(4, &x, None), cost.quadratise(9, &x, None));
        assert!(t.cost(4, &x, None) != cost.cost(4, &x, None));
    }
}
