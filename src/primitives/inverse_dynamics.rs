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
    let Some(chol) = crate::linalg::Cholesky::new(m) else {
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
        _ => crate::planner::box_qp::box_qp(&q, &c, &(-limits), limits, &clipped)
            .map_or(clipped, |s| s.x),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::box_qp::tests::brute_force;
    use crate::rng;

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
            let reference = brute_force(&q, &(q * (m * a + bias)), &(-lim), &lim);
            let (e, e_ref) = (
                acceleration_error(&m_inv, &bias, &a, &u),
                acceleration_error(&m_inv, &bias, &a, &reference),
            );
            assert!(e <= e_ref * (1.0 + 1e-9) + 1e-9, "{e} > {e_ref}");
            assert!((0..4).all(|i| u[i].abs() <= lim[i]));
        }
    }
}
