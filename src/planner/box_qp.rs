//! Small quadratic programmes over a box, `min ½ x'Q x − c'x` subject to `lo ≤ x ≤ hi`
//! with `Q` positive definite: the control step of the box-constrained backward pass
//! (Box-DDP, Tassa, Mansard and Todorov 2014) and the torque-limited inverse dynamics of
//! the DMP. Solved exactly by a primal active-set method on statically sized matrices.

use crate::linalg::Cholesky;
use nalgebra::{SMatrix, SVector};

/// Where a component of the solution sits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Bound {
    /// Strictly inside its interval.
    Free,
    /// At its lower bound.
    Lower,
    /// At its upper bound.
    Upper,
}

/// The solution of a box QP and its active set.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoxQp<const N: usize> {
    /// The minimiser.
    pub x: SVector<f64, N>,
    /// Which components are at a bound.
    pub active: [Bound; N],
}

impl<const N: usize> BoxQp<N> {
    /// `Q` with the rows and columns of bound components replaced by the identity's: its
    /// Cholesky factor solves the free block `Q_FF` alone (rows of bound components give 0
    /// when their right-hand side is 0). `None` if `Q_FF` is not positive definite.
    pub fn free_block(&self, q: &SMatrix<f64, N, N>) -> Option<Cholesky<N>> {
        Cholesky::new(&reduced(q, &self.active))
    }

    /// True when component `i` is at a bound.
    pub fn is_bound(&self, i: usize) -> bool {
        self.active[i] != Bound::Free
    }
}

fn reduced<const N: usize>(q: &SMatrix<f64, N, N>, active: &[Bound; N]) -> SMatrix<f64, N, N> {
    SMatrix::<f64, N, N>::from_fn(|i, j| {
        if active[i] != Bound::Free || active[j] != Bound::Free {
            if i == j { 1.0 } else { 0.0 }
        } else {
            q[(i, j)]
        }
    })
}

/// Minimises `½ x'Q x − c'x` over `lo ≤ x ≤ hi` from `x0` (clamped into the box first):
/// solve for the free components with the others at their bounds, step as far as the box
/// allows, release the bound component whose multiplier has the wrong sign; `None` when a
/// free block of `Q` is not positive definite, or an input is not finite or the box is
/// empty (a diverging planner).
pub fn box_qp<const N: usize>(
    q: &SMatrix<f64, N, N>,
    c: &SVector<f64, N>,
    lo: &SVector<f64, N>,
    hi: &SVector<f64, N>,
    x0: &SVector<f64, N>,
) -> Option<BoxQp<N>> {
    let finite = |v: &[f64]| v.iter().all(|e| e.is_finite());
    if !(finite(q.as_slice()) && finite(c.as_slice()) && finite(x0.as_slice()))
        || (0..N).any(|i| lo[i].partial_cmp(&hi[i]).is_none_or(|o| o.is_gt()))
    {
        return None;
    }
    let mut x = SVector::<f64, N>::from_fn(|i, _| x0[i].clamp(lo[i], hi[i]));
    let mut active = [Bound::Free; N];
    for i in 0..N {
        if x[i] <= lo[i] {
            active[i] = Bound::Lower;
        } else if x[i] >= hi[i] {
            active[i] = Bound::Upper;
        }
    }
    // Each pass either binds a component or releases one; 4N passes bound the work (a
    // cycle is not possible in exact arithmetic; the cap guards rounding).
    for _ in 0..4 * N + 4 {
        let mut rhs = SVector::<f64, N>::zeros();
        for i in 0..N {
            if active[i] != Bound::Free {
                rhs[i] = x[i];
                continue;
            }
            rhs[i] = c[i];
            for j in 0..N {
                if active[j] != Bound::Free {
                    rhs[i] -= q[(i, j)] * x[j];
                }
            }
        }
        let p = Cholesky::new(&reduced(q, &active))?.solve(&rhs);
        // The largest step towards p that stays in the box; the component that blocks it.
        let mut alpha = 1.0;
        let mut block = None;
        for i in 0..N {
            if active[i] != Bound::Free {
                continue;
            }
            let d = p[i] - x[i];
            let (bound, side) = if p[i] > hi[i] {
                (hi[i], Bound::Upper)
            } else if p[i] < lo[i] {
                (lo[i], Bound::Lower)
            } else {
                continue;
            };
            let a = ((bound - x[i]) / d).clamp(0.0, 1.0);
            if a < alpha {
                alpha = a;
                block = Some((i, bound, side));
            }
        }
        x += (p - x) * alpha;
        if let Some((i, bound, side)) = block {
            x[i] = bound;
            active[i] = side;
            continue;
        }
        // At the minimiser for this working set: are the bound components' multipliers
        // right? At an upper bound the gradient must point out of the box (g ≤ 0), at a
        // lower bound g ≥ 0.
        let g = q * x - c;
        let mut release = None;
        let mut worst = 0.0;
        for i in 0..N {
            let wrong = match active[i] {
                Bound::Free => continue,
                Bound::Upper => g[i],
                Bound::Lower => -g[i],
            };
            if wrong > worst {
                worst = wrong;
                release = Some(i);
            }
        }
        match release {
            Some(i) => active[i] = Bound::Free,
            None => return Some(BoxQp { x, active }),
        }
    }
    Some(BoxQp { x, active })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::rng;
    use nalgebra::{Matrix4, Vector4};

    /// The global minimiser by enumeration of all 3⁴ active sets (each component at its
    /// lower bound, free or at its upper bound), the reference the active set must match.
    pub(crate) fn brute_force(
        q: &Matrix4<f64>,
        c: &Vector4<f64>,
        lo: &Vector4<f64>,
        hi: &Vector4<f64>,
    ) -> Vector4<f64> {
        let f = |u: &Vector4<f64>| 0.5 * u.dot(&(q * u)) - c.dot(u);
        let mut best = Vector4::zeros();
        let mut best_f = f64::INFINITY;
        for code in 0..81 {
            let mut state = [0usize; 4];
            let mut x = code;
            for s in state.iter_mut() {
                *s = x % 3;
                x /= 3;
            }
            let mut k = Matrix4::<f64>::identity();
            let mut rhs = Vector4::<f64>::zeros();
            let val = |i: usize| if state[i] == 0 { lo[i] } else { hi[i] };
            for i in 0..4 {
                if state[i] != 1 {
                    rhs[i] = val(i);
                    continue;
                }
                rhs[i] = c[i];
                for j in 0..4 {
                    if state[j] != 1 {
                        rhs[i] -= q[(i, j)] * val(j);
                    } else {
                        k[(i, j)] = q[(i, j)];
                    }
                }
            }
            let u = k.lu().solve(&rhs).unwrap();
            let tol = 1e-12 * (1.0 + hi.amax() + lo.amax());
            if (0..4).all(|i| u[i] >= lo[i] - tol && u[i] <= hi[i] + tol) && f(&u) < best_f {
                best_f = f(&u);
                best = u;
            }
        }
        best
    }

    #[test]
    fn non_finite_inputs_or_an_empty_box_give_none_not_a_panic() {
        let q = Matrix4::<f64>::identity();
        let c = Vector4::new(1.0, -1.0, 0.5, 0.0);
        let (lo, hi) = (Vector4::from_element(-1.0), Vector4::from_element(1.0));
        let z = Vector4::zeros();
        let nan = Vector4::new(f64::NAN, 0.0, 0.0, 0.0);
        assert!(box_qp(&q, &c, &lo, &hi, &z).is_some());
        assert!(box_qp(&q, &c, &nan, &hi, &z).is_none());
        assert!(box_qp(&q, &c, &lo, &(hi - nan), &z).is_none());
        assert!(box_qp(&q, &(c + nan), &lo, &hi, &z).is_none());
        assert!(box_qp(&q, &c, &lo, &hi, &nan).is_none());
        assert!(box_qp(&(q * f64::INFINITY), &c, &lo, &hi, &z).is_none());
        assert!(box_qp(&q, &c, &hi, &lo, &z).is_none());
    }

    #[test]
    fn the_active_set_finds_the_global_minimiser_of_random_box_problems() {
        let mut r = rng::stream(3, &[]);
        for _ in 0..2000 {
            let b = Matrix4::from_fn(|_, _| r.normal());
            let q = b * b.transpose() + Matrix4::identity() * 0.01;
            let c = Vector4::from_fn(|_, _| 10.0 * r.normal());
            // Asymmetric boxes, some containing 0 and some not.
            let lo = Vector4::from_fn(|_, _| 5.0 * r.normal() - 3.0);
            let hi = Vector4::from_fn(|i, _| lo[i] + 6.0 * r.uniform());
            let x0 = Vector4::from_fn(|_, _| 5.0 * r.normal());
            let s = box_qp(&q, &c, &lo, &hi, &x0).unwrap();
            let f = |u: &Vector4<f64>| 0.5 * u.dot(&(q * u)) - c.dot(u);
            let reference = brute_force(&q, &c, &lo, &hi);
            assert!(f(&s.x) <= f(&reference) + 1e-9 * (1.0 + f(&reference).abs()));
            for i in 0..4 {
                assert!(s.x[i] >= lo[i] && s.x[i] <= hi[i]);
                match s.active[i] {
                    Bound::Lower => assert_eq!(s.x[i], lo[i]),
                    Bound::Upper => assert_eq!(s.x[i], hi[i]),
                    Bound::Free => {}
                }
            }
        }
    }
}
