//! Inverse dynamics under torque limits (paper appendix A): the torques whose
//! accelerations come closest to the desired ones, `min_u ‖M⁻¹(u − b) − q̈_des‖²` subject
//! to `|u_i| ≤ u_max,i`, where `M` is the mass matrix and `b = C(q, q̇) q̇ + g(q)`.
//!
//! The paper minimises this error by at most 25 gradient steps; it is a convex quadratic
//! programme over a box, so pmp solves it exactly by a primal active-set method
//! ([`Method::BoxLeastSquares`], the default) and keeps the paper's iteration and plain
//! clipping of the unconstrained solution as the alternatives to measure against.

use nalgebra::{Matrix4, Vector4};
use serde::{Deserialize, Serialize};

/// How the torque-limited inverse dynamics are solved.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// The exact box-constrained least-squares solution (active set).
    BoxLeastSquares,
    /// The paper's scheme: projected gradient steps on the acceleration error from the
    /// clipped solution, at most 25.
    Gradient,
    /// The unconstrained inverse dynamics `M q̈_des + b`, clipped to the limits.
    Clip,
}

/// The acceleration error `‖M⁻¹(u − b) − a‖` of torques `u`, with `m_inv = M⁻¹`.
pub fn acceleration_error(
    m_inv: &Matrix4<f64>,
    bias: &Vector4<f64>,
    a: &Vector4<f64>,
    u: &Vector4<f64>,
) -> f64 {
    (m_inv * (u - bias) - a).norm()
}

/// The torques within `limits` whose accelerations are closest to `a` (see the module
/// documentation), for mass matrix `m` and bias torques `bias`.
pub fn limited_torques(
    m: &Matrix4<f64>,
    bias: &Vector4<f64>,
    a: &Vector4<f64>,
    limits: &Vector4<f64>,
    method: Method,
) -> Vector4<f64> {
    let unconstrained = m * a + bias;
    let clip = |u: &Vector4<f64>| Vector4::from_fn(|i, _| u[i].clamp(-limits[i], limits[i]));
    let clipped = clip(&unconstrained);
    if method == Method::Clip || clipped == unconstrained {
        return clipped;
    }
    // ½ u'Qu - c'u with Q = M⁻², c = M⁻² u*: the same minimiser as the acceleration error.
    let Some(chol) = m.cholesky() else {
        return clipped;
    };
    let m_inv = chol.inverse();
    let q = m_inv * m_inv;
    let c = q * unconstrained;
    match method {
        Method::Gradient => {
            // A step of 1 / trace(Q) never exceeds 1 / λ_max(Q): each step descends.
            let step = 1.0 / q.trace();
            let mut u = clipped;
            for _ in 0..25 {
                u = clip(&(u - (q * u - c) * step));
            }
            u
        }
        _ => active_set(&q, &c, limits, clipped),
    }
}

/// The primal active-set method for `min ½u'Qu − c'u` over `|u_i| ≤ limits_i` from the
/// feasible point `u0`: solve for the free torques with the others at their bounds, step
/// as far as the box allows, free the bound torque whose multiplier has the wrong sign.
fn active_set(
    q: &Matrix4<f64>,
    c: &Vector4<f64>,
    limits: &Vector4<f64>,
    u0: Vector4<f64>,
) -> Vector4<f64> {
    let mut u = u0;
    let mut at_bound = [false; 4];
    for i in 0..4 {
        at_bound[i] = u[i].abs() >= limits[i];
    }
    for _ in 0..32 {
        // The reduced system: free rows of Q, identity rows for the bound torques.
        let mut k = Matrix4::<f64>::identity();
        let mut rhs = Vector4::<f64>::zeros();
        for i in 0..4 {
            if at_bound[i] {
                rhs[i] = u[i];
                continue;
            }
            rhs[i] = c[i];
            for j in 0..4 {
                if at_bound[j] {
                    rhs[i] -= q[(i, j)] * u[j];
                } else {
                    k[(i, j)] = q[(i, j)];
                }
            }
        }
        let Some(p) = k.cholesky().map(|ch| ch.solve(&rhs)) else {
            return u;
        };
        // The largest step towards p that stays in the box; the torque that blocks it.
        let mut alpha = 1.0;
        let mut block = None;
        for i in 0..4 {
            let d = p[i] - u[i];
            if !at_bound[i] && p[i].abs() > limits[i] {
                let bound = limits[i].copysign(d);
                let a = ((bound - u[i]) / d).clamp(0.0, 1.0);
                if a < alpha {
                    alpha = a;
                    block = Some(i);
                }
            }
        }
        u += (p - u) * alpha;
        if let Some(i) = block {
            u[i] = limits[i].copysign(u[i]);
            at_bound[i] = true;
            continue;
        }
        // At the minimiser for this working set: are the bound torques' multipliers right?
        let g = q * u - c;
        let mut release = None;
        let mut worst = 0.0;
        for i in 0..4 {
            // At the upper bound the gradient must point out (g ≤ 0); at the lower, g ≥ 0.
            let wrong = if u[i] > 0.0 { g[i] } else { -g[i] };
            if at_bound[i] && wrong > worst {
                worst = wrong;
                release = Some(i);
            }
        }
        match release {
            Some(i) => at_bound[i] = false,
            None => return u,
        }
    }
    u
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng;

    /// The global minimiser by enumeration of all 3⁴ active sets (each torque at its lower
    /// bound, free or at its upper bound), the reference the active set must match.
    fn brute_force(q: &Matrix4<f64>, c: &Vector4<f64>, lim: &Vector4<f64>) -> Vector4<f64> {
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
            let val = |i: usize| if state[i] == 0 { -lim[i] } else { lim[i] };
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
            if (0..4).all(|i| u[i].abs() <= lim[i] * (1.0 + 1e-12)) && f(&u) < best_f {
                best_f = f(&u);
                best = u;
            }
        }
        best
    }

    #[test]
    fn the_active_set_finds_the_global_minimiser_of_random_box_problems() {
        let mut r = rng::stream(3, &[]);
        for _ in 0..500 {
            let b = Matrix4::from_fn(|_, _| r.normal());
            let m = b * b.transpose() + Matrix4::identity() * 0.1;
            let a = Vector4::from_fn(|_, _| 30.0 * r.normal());
            let bias = Vector4::from_fn(|_, _| 10.0 * r.normal());
            let lim = Vector4::from_fn(|_, _| 1.0 + 20.0 * r.uniform());
            let u = limited_torques(&m, &bias, &a, &lim, Method::BoxLeastSquares);
            let m_inv = m.try_inverse().unwrap();
            let q = m_inv * m_inv;
            let reference = brute_force(&q, &(q * (m * a + bias)), &lim);
            let (e, e_ref) = (
                acceleration_error(&m_inv, &bias, &a, &u),
                acceleration_error(&m_inv, &bias, &a, &reference),
            );
            assert!(e <= e_ref * (1.0 + 1e-9) + 1e-9, "{e} > {e_ref}");
            assert!((0..4).all(|i| u[i].abs() <= lim[i]));
        }
    }
}
