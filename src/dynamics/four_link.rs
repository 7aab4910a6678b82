//! The planar 4-link robot of the balancing task (paper section 4.2;
//! `shared/spec/balance.md`): shank (ankle joint), thigh (knee), torso (hip) and an arm
//! hinged at the top of the torso (shoulder), standing on a fixed foot.
//!
//! Coordinates are relative joint angles, counter-clockwise positive, 0 with every link
//! vertical (the arm at 0 hangs down along the torso). The state and control are in the
//! paper's order: `x = [arm, hip, knee, ankle, their velocities]`, `u` the four torques;
//! internally the chain runs from the foot up (ankle, knee, hip, shoulder).
//!
//! The dynamics are computed by the recursive Newton-Euler algorithm (inverse dynamics;
//! its four passes at unit accelerations, with their zero terms left out, give the mass
//! matrix), generic over the numbers of a pass (`Pass`), so that evaluating them on
//! dual numbers gives their exact Jacobians. The planner's linearisations may instead take
//! the Jacobians of the chain's Lagrangian in absolute link angles in closed form
//! ([`Jacobians::ClosedForm`]): the same derivatives up to rounding, in less time.

// Index loops over joints read as the recursions they implement.
#![allow(clippy::needless_range_loop)]

use super::ContinuousDynamics;
use super::dual::{Dual, Head, Scalar, Tail};
use super::lanes::{LANES, Lanes};
use super::sine::Sine;
use crate::linalg::{Cholesky, mul};
use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};
use std::marker::PhantomData;
use std::ops::{Add, Div, Mul, Neg, Sub};

/// One link: its proximal joint is where it hangs from its parent.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Link {
    /// Length (m): the distance from the proximal joint to the next link's joint.
    pub length: f64,
    /// Mass (kg).
    pub mass: f64,
    /// Centre of mass along the link from its proximal joint (m).
    pub com: f64,
    /// Moment of inertia about the centre of mass (kg m²).
    pub inertia: f64,
}

/// The robot's parameters (the spec's table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FourLink {
    /// Shank, thigh, torso, arm: from the foot up.
    pub links: [Link; 4],
    /// Gravity (m/s²).
    pub gravity: f64,
    /// The sines and cosines it computes with: glibc's (the default) or pmp's own, the
    /// same on every platform ([`Sine`]).
    #[serde(default, skip_serializing_if = "Sine::is_libm")]
    pub sine: Sine,
    /// How the planner's linearisations differentiate the dynamics: the Newton-Euler pass
    /// on dual numbers (the default) or the Lagrangian's closed form ([`Jacobians`]).
    #[serde(default, skip_serializing_if = "Jacobians::is_duals")]
    pub jacobians: Jacobians,
}

/// How [`FourLink`]'s Jacobians `∂ẋ/∂(x, u)` are computed. Both are exact; their last
/// bits differ, so every plan's do too. The forward dynamics (the simulator, the planner's
/// roll-outs) are the same either way.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Jacobians {
    /// The Newton-Euler pass on dual numbers: the default, with which every result so far
    /// was made.
    #[default]
    Duals,
    /// The Lagrangian in absolute link angles, differentiated by hand
    /// ([`FourLink::xdot_and_jacobians`]'s closed form).
    ClosedForm,
}

impl Jacobians {
    /// True for the default, [`Jacobians::Duals`] (settings leave it unwritten).
    pub fn is_duals(&self) -> bool {
        *self == Jacobians::Duals
    }
}

impl Default for FourLink {
    fn default() -> Self {
        let l = |length, mass, com, inertia| Link {
            length,
            mass,
            com,
            inertia,
        };
        Self {
            links: [
                l(0.339, 6.58, 0.241, 0.055),
                l(0.353, 14.44, 0.212, 0.202),
                l(0.698, 38.97, 0.332, 1.485),
                // The arm hangs down from the shoulder at arm angle 0.
                l(0.611, 10.01, -0.364, 0.392),
            ],
            gravity: 9.81,
            sine: Sine::Libm,
            jacobians: Jacobians::Duals,
        }
    }
}

/// Chain index (foot up) of paper index (arm, hip, knee, ankle).
#[inline]
fn chain<T: Copy>(v: [T; 4]) -> [T; 4] {
    [v[3], v[2], v[1], v[0]]
}

#[inline]
fn cross<Q: Mul<T, Output = T>, T: Sub<Output = T>>(a: (Q, Q), b: (T, T)) -> T {
    a.0 * b.1 - a.1 * b.0
}

/// A link's unit vector across it and its arms (see [`FourLink::arms`]).
#[derive(Clone, Copy, Debug, Default)]
struct Arms<E = f64> {
    n: (E, E),
    to_joint: (E, E),
    to_child: (E, E),
}

/// The number types of one Newton-Euler pass: `Q` for what depends on the angles alone
/// (the links' sines and cosines), `V` for what depends on the velocities alone (ω), `T`
/// for the rest; accelerations are constants. On [`Values`] all three are `f64` (or
/// [`Lanes`] of them, on [`Plain`]); on [`Derivatives`] they are dual numbers over
/// `(q, q̇)` that do not carry their known-zero halves (the same numbers as a pass on
/// 8-component duals).
trait Pass {
    type Q: Copy
        + Neg<Output = Self::Q>
        + Mul<f64, Output = Self::Q>
        + Sub<Self::T, Output = Self::T>
        + Mul<Self::T, Output = Self::T>;
    type V: Copy
        + Default
        + Add<Output = Self::V>
        + Mul<Output = Self::V>
        + Mul<Self::Q, Output = Self::T>;
    type T: Copy
        + Default
        + Add<Output = Self::T>
        + Sub<Output = Self::T>
        + Mul<f64, Output = Self::T>
        + Add<f64, Output = Self::T>;
}

/// A pass on plain numbers: `f64`, or [`Lanes`] of several postures at once.
struct Plain<L>(PhantomData<L>);

/// A pass on `f64`.
type Values = Plain<f64>;

impl<L: PlainNumber> Pass for Plain<L> {
    type Q = L;
    type V = L;
    type T = L;
}

/// The numbers the forward dynamics runs on ([`FourLink::accelerations_of`]): `f64`, or
/// [`Lanes`] of several states, each lane the same operations as on `f64`.
trait PlainNumber: Scalar + Default + Add<f64, Output = Self> + Div<Output = Self> {
    /// The mass matrix (chain order) at the posture given by [`FourLink::trig`].
    fn mass_matrix(robot: &FourLink, trig: &[(Self, Self); 4]) -> [[Self; 4]; 4];
}

impl PlainNumber for f64 {
    #[inline]
    fn mass_matrix(robot: &FourLink, trig: &[(f64, f64); 4]) -> [[f64; 4]; 4] {
        robot.mass_matrix_at(trig)
    }
}

impl PlainNumber for Lanes {
    /// Column by column, each posture in its lane.
    #[inline]
    fn mass_matrix(robot: &FourLink, trig: &[(Lanes, Lanes); 4]) -> [[Lanes; 4]; 4] {
        robot.mass_columns(&robot.arms(trig))
    }
}

/// A pass that also carries the derivatives with respect to `(q, q̇)`.
struct Derivatives;

impl Pass for Derivatives {
    type Q = Head;
    type V = Tail;
    type T = Dual<8>;
}

impl FourLink {
    /// Inverse dynamics in chain order: the joint torques for `q, qd, qdd`, with gravity
    /// scaled by `g` (0 to get the mass matrix).
    fn rnea(&self, q: &[f64; 4], qd: &[f64; 4], qdd: &[f64; 4], g: f64) -> [f64; 4] {
        self.rnea_at::<Values>(&self.trig(q), qd, qdd, g)
    }

    /// The sines and cosines of the links' absolute angles (chain order), which every
    /// Newton-Euler pass at the same posture shares.
    fn trig<T: Scalar>(&self, q: &[T; 4]) -> [(T, T); 4] {
        let mut phi = T::cst(0.0);
        let mut angles = [phi; 4];
        for i in 0..4 {
            phi = phi + q[i];
            angles[i] = phi;
        }
        T::sin_cos4_by(angles, self.sine)
    }

    /// [`Self::rnea`] at a posture given by [`Self::trig`], on the numbers of `P`.
    fn rnea_at<P: Pass>(
        &self,
        trig: &[(P::Q, P::Q); 4],
        qd: &[P::V; 4],
        qdd: &[f64; 4],
        g: f64,
    ) -> [P::T; 4] {
        let zero = P::T::default();
        let mut om = P::V::default();
        let mut al = 0.0;
        let mut pa = (zero, zero); // joint acceleration
        let e = trig.map(|(s, c)| (-s, c));
        let mut ac = [(zero, zero); 4];
        let mut acc = [0.0; 4];
        for i in 0..4 {
            om = om + qd[i];
            al += qdd[i];
            let (s, c) = trig[i];
            let ei = e[i];
            let ni = (-c, -s);
            let l = &self.links[i];
            // (α n - ω² e): the acceleration of a point at unit distance along the link.
            let w2 = om * om;
            let rel = (ni.0 * al - w2 * ei.0, ni.1 * al - w2 * ei.1);
            ac[i] = (pa.0 + rel.0 * l.com, pa.1 + rel.1 * l.com);
            acc[i] = al;
            if i < 3 {
                pa = (pa.0 + rel.0 * l.length, pa.1 + rel.1 * l.length);
            }
        }
        let mut f_child = (zero, zero);
        let mut tau_child = zero;
        let mut tau = [zero; 4];
        for i in (0..4).rev() {
            let l = &self.links[i];
            let f = (
                ac[i].0 * l.mass + f_child.0,
                (ac[i].1 + g) * l.mass + f_child.1,
            );
            // Arms from the centre of mass to the joint and to the child's joint.
            let to_joint = (e[i].0 * -l.com, e[i].1 * -l.com);
            let child_at = if i < 3 { l.length - l.com } else { 0.0 };
            let to_child = (e[i].0 * child_at, e[i].1 * child_at);
            tau[i] = tau_child + acc[i] * l.inertia - cross(to_joint, f) + cross(to_child, f_child);
            f_child = f;
            tau_child = tau[i];
        }
        tau
    }

    /// The mass matrix in chain order.
    fn mass_matrix(&self, q: &[f64; 4]) -> [[f64; 4]; 4] {
        self.mass_matrix_at(&self.trig(q))
    }

    /// [`Self::mass_matrix`] at a posture given by [`Self::trig`]: column `j` is
    /// [`Self::rnea_at`] with `q̇ = 0`, `q̈ = e_j` and no gravity, with the terms that are
    /// exactly zero there left out (links below `j` do not move; `ω = 0`), so that every
    /// entry is the same number as that pass's (test `mass_matrix_is_rnea_to_the_bit`).
    /// The four columns' passes run side by side, lane `j` column `j`; a link below `j`
    /// passes its child's force down (the lanes compute both cases and keep one).
    fn mass_matrix_at(&self, trig: &[(f64, f64); 4]) -> [[f64; 4]; 4] {
        let arms = self.arms(trig);
        // SAFETY: this build's target has AVX (the cfg), which the function needs.
        #[cfg(all(target_arch = "x86_64", target_feature = "avx"))]
        return unsafe { self.mass_columns_avx(&arms) };
        #[cfg(not(all(target_arch = "x86_64", target_feature = "avx")))]
        return self.mass_columns(&arms);
    }

    /// Per link, for the mass matrix's passes: the unit vector across it (n), and the arms
    /// from its centre of mass to its joint and to its child's joint.
    fn arms<E: PlainNumber>(&self, trig: &[(E, E); 4]) -> [Arms<E>; 4] {
        let mut out = [Arms::default(); 4];
        for i in 0..4 {
            let (s, c) = trig[i];
            let l = &self.links[i];
            let e = (-s, c);
            let child_at = if i < 3 { l.length - l.com } else { 0.0 };
            out[i] = Arms {
                n: (-c, -s),
                to_joint: (e.0 * -l.com, e.1 * -l.com),
                to_child: (e.0 * child_at, e.1 * child_at),
            };
        }
        out
    }

    /// The mass matrix's four column passes, column `j` by column (what
    /// [`Self::mass_columns_avx`] does side by side in vector registers), on `f64` or on
    /// [`Lanes`] of several postures.
    fn mass_columns<E: PlainNumber>(&self, arms: &[Arms<E>; 4]) -> [[E; 4]; 4] {
        let zero = E::default();
        // Links j.. accelerate at unit angular acceleration: α n, α = 1; the joint
        // acceleration is 0 up to link j.
        let (mut pa0, mut pa1) = ([zero; 4], [zero; 4]);
        let mut ac = [([zero; 4], [zero; 4]); 4];
        for i in 0..4 {
            let (l, n) = (&self.links[i], arms[i].n);
            for j in 0..4 {
                ac[i].0[j] = pa0[j] + n.0 * l.com;
                ac[i].1[j] = pa1[j] + n.1 * l.com;
                if i < 3 {
                    let moves = i >= j;
                    pa0[j] = if moves { pa0[j] + n.0 * l.length } else { zero };
                    pa1[j] = if moves { pa1[j] + n.1 * l.length } else { zero };
                }
            }
        }
        let (mut f0, mut f1, mut tau_child) = ([zero; 4], [zero; 4], [zero; 4]);
        let mut m = [[zero; 4]; 4];
        for i in (0..4).rev() {
            let l = &self.links[i];
            let (tj, tc) = (arms[i].to_joint, arms[i].to_child);
            for j in 0..4 {
                let (c0, c1) = (f0[j], f1[j]);
                let at_child = tc.0 * c1 - tc.1 * c0;
                let tau = if i >= j {
                    // The link moves: its own inertia and force.
                    let g0 = ac[i].0[j] * l.mass + c0;
                    let g1 = ac[i].1[j] * l.mass + c1;
                    f0[j] = g0;
                    f1[j] = g1;
                    tau_child[j] + l.inertia - (tj.0 * g1 - tj.1 * g0) + at_child
                } else {
                    // It does not: the child's force passes through.
                    tau_child[j] - (tj.0 * c1 - tj.1 * c0) + at_child
                };
                m[i][j] = tau;
                tau_child[j] = tau;
            }
        }
        m
    }

    /// [`Self::mass_columns`] with each lane array in one AVX register: the same
    /// operations lane by lane (IEEE arithmetic, no fused multiply-adds), so the same bits.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx"))]
    #[target_feature(enable = "avx")]
    fn mass_columns_avx(&self, arms: &[Arms<f64>; 4]) -> [[f64; 4]; 4] {
        use std::arch::x86_64::{
            _mm256_add_pd, _mm256_blend_pd, _mm256_mul_pd, _mm256_set1_pd, _mm256_setzero_pd,
            _mm256_storeu_pd, _mm256_sub_pd,
        };
        macro_rules! b {
            ($v:expr) => {
                _mm256_set1_pd($v)
            };
        }
        // Lanes j <= i: the columns whose pass moves link i.
        macro_rules! moves {
            ($i:expr, $still:expr, $moving:expr) => {
                match $i {
                    0 => _mm256_blend_pd::<0b0001>($still, $moving),
                    1 => _mm256_blend_pd::<0b0011>($still, $moving),
                    2 => _mm256_blend_pd::<0b0111>($still, $moving),
                    _ => $moving,
                }
            };
        }
        let zero = _mm256_setzero_pd();
        let (mut pa0, mut pa1) = (zero, zero);
        let mut ac = [(zero, zero); 4];
        for i in 0..4 {
            let (l, n) = (&self.links[i], arms[i].n);
            ac[i] = (
                _mm256_add_pd(pa0, b!(n.0 * l.com)),
                _mm256_add_pd(pa1, b!(n.1 * l.com)),
            );
            if i < 3 {
                pa0 = moves!(i, zero, _mm256_add_pd(pa0, b!(n.0 * l.length)));
                pa1 = moves!(i, zero, _mm256_add_pd(pa1, b!(n.1 * l.length)));
            }
        }
        let (mut f0, mut f1, mut tau_child) = (zero, zero, zero);
        let mut m = [[0.0; 4]; 4];
        for i in (0..4).rev() {
            let l = &self.links[i];
            let (tj, tc) = (arms[i].to_joint, arms[i].to_child);
            let (c0, c1) = (f0, f1);
            let at_child = _mm256_sub_pd(_mm256_mul_pd(b!(tc.0), c1), _mm256_mul_pd(b!(tc.1), c0));
            let g0 = _mm256_add_pd(_mm256_mul_pd(ac[i].0, b!(l.mass)), c0);
            let g1 = _mm256_add_pd(_mm256_mul_pd(ac[i].1, b!(l.mass)), c1);
            let cross_g = _mm256_sub_pd(_mm256_mul_pd(b!(tj.0), g1), _mm256_mul_pd(b!(tj.1), g0));
            let moving = _mm256_add_pd(
                _mm256_sub_pd(_mm256_add_pd(b!(l.inertia), tau_child), cross_g),
                at_child,
            );
            let cross_c = _mm256_sub_pd(_mm256_mul_pd(b!(tj.0), c1), _mm256_mul_pd(b!(tj.1), c0));
            let still = _mm256_add_pd(_mm256_sub_pd(tau_child, cross_c), at_child);
            let tau = moves!(i, still, moving);
            // SAFETY: `m[i]` holds four f64, the store's width; unaligned stores allowed.
            unsafe { _mm256_storeu_pd(m[i].as_mut_ptr(), tau) };
            f0 = moves!(i, c0, g0);
            f1 = moves!(i, c1, g1);
            tau_child = tau;
        }
        m
    }

    /// The mass matrix column by column from [`Self::rnea_at`] (what
    /// [`Self::mass_matrix_at`] reproduces).
    #[cfg(test)]
    fn mass_matrix_by_rnea(&self, trig: &[(f64, f64); 4]) -> [[f64; 4]; 4] {
        let mut m = [[0.0; 4]; 4];
        for j in 0..4 {
            let mut e = [0.0; 4];
            e[j] = 1.0;
            let col = self.rnea_at::<Values>(trig, &[0.0; 4], &e, 0.0);
            for i in 0..4 {
                m[i][j] = col[i];
            }
        }
        m
    }

    /// Forward dynamics in paper order: joint accelerations for angles, velocities and torques.
    pub fn accelerations(&self, q: [f64; 4], qd: [f64; 4], tau: [f64; 4]) -> [f64; 4] {
        self.accelerations_of(q, qd, tau)
    }

    /// [`Self::accelerations`] of [`LANES`] states at once, lane `l` the accelerations of
    /// state `l`, the same numbers as one at a time (test `lanes_are_one_at_a_time_to_the_bit`).
    pub fn accelerations_lanes(
        &self,
        q: [Lanes; 4],
        qd: [Lanes; 4],
        tau: [Lanes; 4],
    ) -> [Lanes; 4] {
        self.accelerations_of(q, qd, tau)
    }

    /// [`Self::accelerations`] on the numbers of `L`.
    #[inline]
    fn accelerations_of<L: PlainNumber>(&self, q: [L; 4], qd: [L; 4], tau: [L; 4]) -> [L; 4] {
        let (q, qd, tau) = (chain(q), chain(qd), chain(tau));
        let zero = L::default();
        let trig = self.trig(&q);
        let bias = self.rnea_at::<Plain<L>>(&trig, &qd, &[0.0; 4], self.gravity);
        let mut m = L::mass_matrix(self, &trig);
        let mut b = [zero; 4];
        for i in 0..4 {
            b[i] = tau[i] - bias[i];
        }
        // Gaussian elimination (M is symmetric positive definite: no pivoting needed).
        for c in 0..4 {
            for r in (c + 1)..4 {
                let f = m[r][c] / m[c][c];
                for k in c..4 {
                    m[r][k] = m[r][k] - f * m[c][k];
                }
                b[r] = b[r] - f * b[c];
            }
        }
        let mut x = [zero; 4];
        for r in (0..4).rev() {
            let mut s = b[r];
            for k in (r + 1)..4 {
                s = s - m[r][k] * x[k];
            }
            x[r] = s / m[r][r];
        }
        chain(x)
    }

    /// The torques (paper order) that hold the posture `q` still against gravity.
    pub fn gravity_torques(&self, q: &[f64; 4]) -> [f64; 4] {
        chain(self.rnea(&chain(*q), &[0.0; 4], &[0.0; 4], self.gravity))
    }

    /// The bias torques `C(q, q̇) q̇ + g(q)` (paper order): what the joints need for zero
    /// acceleration, so that `M q̈ = τ - bias`.
    pub fn bias_torques(&self, q: &[f64; 4], qd: &[f64; 4]) -> [f64; 4] {
        chain(self.rnea(&chain(*q), &chain(*qd), &[0.0; 4], self.gravity))
    }

    /// The mass matrix in paper order.
    pub fn mass(&self, q: &[f64; 4]) -> SMatrix<f64, 4, 4> {
        let m = self.mass_matrix(&chain(*q));
        SMatrix::<f64, 4, 4>::from_fn(|i, j| m[3 - i][3 - j])
    }

    /// Kinetic plus potential energy of a state (potential 0 at the foot's height).
    pub fn energy(&self, x: &SVector<f64, 8>) -> f64 {
        let q = [x[0], x[1], x[2], x[3]];
        let qd = SVector::<f64, 4>::new(x[4], x[5], x[6], x[7]);
        let kinetic = 0.5 * qd.dot(&(self.mass(&q) * qd));
        let potential: f64 = self
            .com_positions(&q)
            .iter()
            .zip(&self.links)
            .map(|(p, l)| l.mass * self.gravity * p.1)
            .sum();
        kinetic + potential
    }

    /// Joint positions from the foot up (ankle, knee, hip, shoulder) and the arm's tip.
    pub fn joint_positions(&self, q: &[f64; 4]) -> [(f64, f64); 5] {
        let q = chain(*q);
        let mut out = [(0.0, 0.0); 5];
        let (mut phi, mut p) = (0.0, (0.0, 0.0));
        for i in 0..4 {
            phi += q[i];
            let l = &self.links[i];
            out[i] = p;
            // The arm's far end: from the shoulder along the arm, which hangs at angle 0.
            let len = if i == 3 { -l.length } else { l.length };
            let (sin, cos) = phi.sin_cos_by(self.sine);
            let next = (p.0 - len * sin, p.1 + len * cos);
            if i < 3 {
                p = next;
            }
            out[i + 1] = next;
        }
        out
    }

    /// Centres of mass, from the foot up.
    pub fn com_positions(&self, q: &[f64; 4]) -> [(f64, f64); 4] {
        let joints = self.joint_positions(q);
        let q = chain(*q);
        let mut phi = 0.0;
        let mut out = [(0.0, 0.0); 4];
        for i in 0..4 {
            phi += q[i];
            let c = self.links[i].com;
            let (sin, cos) = phi.sin_cos_by(self.sine);
            out[i] = (joints[i].0 - c * sin, joints[i].1 + c * cos);
        }
        out
    }

    /// The joint velocities (paper order) right after a horizontal impulse `force` (N s)
    /// at a point `at` metres along link `link` (chain index: 2 = torso), from rest:
    /// `qd = M^-1 J_p' [F, 0]` (spec: the push).
    pub fn impulse_response(&self, q: &[f64; 4], link: usize, at: f64, force: f64) -> [f64; 4] {
        let qc = chain(*q);
        // J_p column j: Σ over links k in j..=link of (lever_k n_k), x component only.
        let mut phis = [0.0; 4];
        let mut acc = 0.0;
        for i in 0..4 {
            acc += qc[i];
            phis[i] = acc;
        }
        let mut jx = [0.0; 4];
        for (j, jxj) in jx.iter_mut().enumerate() {
            for (k, phi) in phis.iter().enumerate().take(link + 1).skip(j) {
                let lever = if k == link { at } else { self.links[k].length };
                *jxj += lever * -phi.sin_cos_by(self.sine).1;
            }
        }
        // In paper order, solve M qd = J' F.
        let m = self.mass(q);
        let rhs =
            SVector::<f64, 4>::new(jx[3] * force, jx[2] * force, jx[1] * force, jx[0] * force);
        let qd = m
            .cholesky()
            .map(|c| c.solve(&rhs))
            .unwrap_or_else(SVector::zeros);
        [qd[0], qd[1], qd[2], qd[3]]
    }
}

impl ContinuousDynamics<8, 4> for FourLink {
    fn xdot(&self, x: &SVector<f64, 8>, u: &SVector<f64, 4>) -> SVector<f64, 8> {
        let a = self.accelerations(
            [x[0], x[1], x[2], x[3]],
            [x[4], x[5], x[6], x[7]],
            [u[0], u[1], u[2], u[3]],
        );
        SVector::<f64, 8>::from([x[4], x[5], x[6], x[7], a[0], a[1], a[2], a[3]])
    }

    fn xdot_lanes(
        &self,
        x: &[SVector<f64, 8>; LANES],
        u: &[SVector<f64, 4>; LANES],
    ) -> [SVector<f64, 8>; LANES] {
        let q = [0, 1, 2, 3].map(|i| Lanes::gather(|l| x[l][i]));
        let qd = [4, 5, 6, 7].map(|i| Lanes::gather(|l| x[l][i]));
        let tau = [0, 1, 2, 3].map(|i| Lanes::gather(|l| u[l][i]));
        let a = self.accelerations_lanes(q, qd, tau);
        std::array::from_fn(|l| {
            let v = &x[l];
            SVector::<f64, 8>::from([
                v[4], v[5], v[6], v[7], a[0].0[l], a[1].0[l], a[2].0[l], a[3].0[l],
            ])
        })
    }

    fn jacobians(
        &self,
        x: &SVector<f64, 8>,
        u: &SVector<f64, 4>,
    ) -> (SMatrix<f64, 8, 8>, SMatrix<f64, 8, 4>) {
        let (_, fx, fu) = self.xdot_and_jacobians(x, u);
        (fx, fu)
    }

    fn is_second_order(&self) -> bool {
        true
    }

    /// From the inverse dynamics `τ = ID(q, q̇, q̈) = M(q) q̈ + b(q, q̇)`: at the forward
    /// dynamics' `q̈`, `∂q̈/∂(q, q̇) = -M⁻¹ ∂ID/∂(q, q̇)` (q̈ held) and `∂q̈/∂τ = M⁻¹`. One
    /// Newton-Euler pass on dual numbers over `(q, q̇)` that leave out their known-zero
    /// halves, instead of the forward dynamics on 12-component ones.
    fn xdot_and_jacobians(
        &self,
        x: &SVector<f64, 8>,
        u: &SVector<f64, 4>,
    ) -> (SVector<f64, 8>, SMatrix<f64, 8, 8>, SMatrix<f64, 8, 4>) {
        if self.jacobians == Jacobians::ClosedForm {
            return self.xdot_and_jacobians_closed(x, u);
        }
        let qc = chain([x[0], x[1], x[2], x[3]]);
        let trig = self.trig(&qc);
        let mc = self.mass_matrix_at(&trig);
        let bias = self.rnea_at::<Values>(
            &trig,
            &chain([x[4], x[5], x[6], x[7]]),
            &[0.0; 4],
            self.gravity,
        );
        let (minv, qdd) = solve_mass(&mc, &bias, u);
        // Angles are inputs 0-3, velocities 4-7: `Head` and `Tail` carry only their own.
        let v = |i: usize, val: f64| Dual::<4>::var(val, i);
        let q = chain([v(0, x[0]), v(1, x[1]), v(2, x[2]), v(3, x[3])]);
        let qd = chain([v(0, x[4]), v(1, x[5]), v(2, x[6]), v(3, x[7])].map(Tail));
        // The dual angles' values are the sums `trig` took the sines and cosines of.
        let mut phi = Dual::cst(0.0);
        let trig_d: [(Head, Head); 4] = std::array::from_fn(|i| {
            phi = phi + q[i];
            let (s, c) = phi.with_sin_cos(trig[i]);
            (Head(s), Head(c))
        });
        let acc = chain([qdd[0], qdd[1], qdd[2], qdd[3]]);
        let id = chain(self.rnea_at::<Derivatives>(&trig_d, &qd, &acc, self.gravity));
        let d_id = SMatrix::<f64, 4, 8>::from_fn(|i, j| id[i].d[j]);
        state_jacobians(x, &qdd, &minv, &d_id)
    }
}

/// `M⁻¹` and `q̈ = M⁻¹ (τ − b)` (paper order) from the mass matrix and the bias torques
/// in chain order; `M⁻¹` all NaN where `M` is not positive definite.
fn solve_mass(
    mc: &[[f64; 4]; 4],
    bias: &[f64; 4],
    u: &SVector<f64, 4>,
) -> (SMatrix<f64, 4, 4>, SVector<f64, 4>) {
    let m = SMatrix::<f64, 4, 4>::from_fn(|i, j| mc[3 - i][3 - j]);
    let minv = Cholesky::new(&m)
        .map(|c| c.inverse())
        .unwrap_or_else(|| SMatrix::from_element(f64::NAN));
    let qdd = mul(&minv, &(u - SVector::<f64, 4>::from(chain(*bias))));
    (minv, qdd)
}

/// `ẋ` and its Jacobians for a second-order plant from `q̈`, `∂q̈/∂τ = M⁻¹` and the inverse
/// dynamics' `∂ID/∂(q, q̇)` at that `q̈` (paper order): `∂q̈/∂(q, q̇) = −M⁻¹ ∂ID/∂(q, q̇)`.
fn state_jacobians(
    x: &SVector<f64, 8>,
    qdd: &SVector<f64, 4>,
    minv: &SMatrix<f64, 4, 4>,
    d_id: &SMatrix<f64, 4, 8>,
) -> (SVector<f64, 8>, SMatrix<f64, 8, 8>, SMatrix<f64, 8, 4>) {
    let d_qdd = -mul(minv, d_id);
    let mut fx = SMatrix::<f64, 8, 8>::zeros();
    let mut fu = SMatrix::<f64, 8, 4>::zeros();
    for i in 0..4 {
        fx[(i, 4 + i)] = 1.0;
    }
    fx.fixed_view_mut::<4, 8>(4, 0).copy_from(&d_qdd);
    fu.fixed_view_mut::<4, 4>(4, 0).copy_from(minv);
    let xdot = SVector::<f64, 8>::from([x[4], x[5], x[6], x[7], qdd[0], qdd[1], qdd[2], qdd[3]]);
    (xdot, fx, fu)
}

impl FourLink {
    /// The constants of the chain's kinetic and potential energy in absolute link angles
    /// `φ_j = q_0 + … + q_j` (chain order): `A_jk = Σ_i m_i d_ij d_ik` and `G_j = Σ_i m_i
    /// d_ij`, where `d_ij` is how far link `i`'s centre of mass moves per radian of link
    /// `j` (`l_j` below it, `c_i` itself, 0 above), so that
    /// `T = ½ Σ_jk (A_jk cos(φ_j − φ_k) + δ_jk I_j) φ̇_j φ̇_k` and
    /// `V = g Σ_j G_j cos φ_j`. In closed form, with `μ_j` the
    /// mass above link `j`: `G_j = m_j c_j + l_j μ_j`, `A_jj = m_j c_j² + l_j² μ_j` and
    /// `A_jk = l_j G_k` for `j < k`.
    #[inline]
    fn lagrangian_constants(&self) -> ([[f64; 4]; 4], [f64; 4]) {
        let l = &self.links;
        let above = [
            l[1].mass + l[2].mass + l[3].mass,
            l[2].mass + l[3].mass,
            l[3].mass,
            0.0,
        ];
        let g: [f64; 4] = std::array::from_fn(|j| l[j].mass * l[j].com + l[j].length * above[j]);
        let mut a = [[0.0; 4]; 4];
        for j in 0..4 {
            a[j][j] = l[j].mass * l[j].com * l[j].com + l[j].length * l[j].length * above[j];
            for k in (j + 1)..4 {
                a[j][k] = l[j].length * g[k];
                a[k][j] = a[j][k];
            }
        }
        (a, g)
    }

    /// [`ContinuousDynamics::xdot_and_jacobians`] from the Lagrangian in absolute angles
    /// ([`Self::lagrangian_constants`]) in closed form, instead of the Newton-Euler pass on
    /// dual numbers: with `c_jk = cos(φ_j − φ_k)`, `s_jk = sin(φ_j − φ_k)`, the generalised
    /// forces on the absolute angles are
    /// `Q_j = Σ_k D_jk φ̈_k + Σ_k A_jk s_jk φ̇_k² − g G_j sin φ_j`, `D_jk = A_jk c_jk + δ_jk I_j`;
    /// the joint torques are `τ_i = Σ_{j ≥ i} Q_j` (`τ = Sᵀ Q`, `φ = S q`), so `M = Sᵀ D S`.
    /// Held at the forward dynamics' `φ̈`, `∂Q_j/∂φ_m = A_jm (s_jm φ̈_m − c_jm φ̇_m²)` for
    /// `m ≠ j`, the diagonal minus the row's other entries and `g G_j cos φ_j`, and
    /// `∂Q_j/∂φ̇_m = 2 A_jm s_jm φ̇_m`; then `∂q̈/∂(q, q̇) = −M⁻¹ Sᵀ ∂Q/∂(φ, φ̇) S`. The same
    /// derivatives as the dual pass's up to rounding.
    fn xdot_and_jacobians_closed(
        &self,
        x: &SVector<f64, 8>,
        u: &SVector<f64, 4>,
    ) -> (SVector<f64, 8>, SMatrix<f64, 8, 8>, SMatrix<f64, 8, 4>) {
        let qc = chain([x[0], x[1], x[2], x[3]]);
        let qdc = chain([x[4], x[5], x[6], x[7]]);
        let trig = self.trig(&qc);
        let (a, gm) = self.lagrangian_constants();
        // Absolute angular velocities.
        let w = prefix(&qdc);
        let mut cd = [[1.0; 4]; 4];
        let mut sd = [[0.0; 4]; 4];
        for j in 0..4 {
            for k in (j + 1)..4 {
                let ((sj, cj), (sk, ck)) = (trig[j], trig[k]);
                let c = cj * ck + sj * sk;
                let s = sj * ck - cj * sk;
                cd[j][k] = c;
                cd[k][j] = c;
                sd[j][k] = s;
                sd[k][j] = -s;
            }
        }
        // D and the bias h on the absolute angles; M = Sᵀ D S and b = Sᵀ h by suffix sums.
        let mut h = [0.0; 4];
        let mut d = [[0.0; 4]; 4];
        for j in 0..4 {
            let mut hj = -self.gravity * gm[j] * trig[j].0;
            for k in 0..4 {
                d[j][k] = a[j][k] * cd[j][k];
                if k != j {
                    hj += a[j][k] * sd[j][k] * (w[k] * w[k]);
                }
            }
            d[j][j] += self.links[j].inertia;
            h[j] = hj;
        }
        let (minv, qdd) = solve_mass(&suffix_both(&d), &suffix(&h), u);
        // Absolute angular accelerations.
        let al = prefix(&chain([qdd[0], qdd[1], qdd[2], qdd[3]]));
        let mut dq = [[0.0; 4]; 4];
        let mut dv = [[0.0; 4]; 4];
        for j in 0..4 {
            let mut diag = -self.gravity * gm[j] * trig[j].1;
            for m in 0..4 {
                if m != j {
                    let p = a[j][m] * (sd[j][m] * al[m] - cd[j][m] * (w[m] * w[m]));
                    dq[j][m] = p;
                    diag -= p;
                    dv[j][m] = 2.0 * a[j][m] * sd[j][m] * w[m];
                }
            }
            dq[j][j] = diag;
        }
        let (jq, jv) = (suffix_both(&dq), suffix_both(&dv));
        let d_id = SMatrix::<f64, 4, 8>::from_fn(|i, j| {
            if j < 4 {
                jq[3 - i][3 - j]
            } else {
                jv[3 - i][7 - j]
            }
        });
        state_jacobians(x, &qdd, &minv, &d_id)
    }
}

/// `S v`: entry `i` is `Σ_{j ≤ i} v_j` (relative joint rates to absolute link rates).
fn prefix(v: &[f64; 4]) -> [f64; 4] {
    let mut out = [0.0; 4];
    let mut sum = 0.0;
    for i in 0..4 {
        sum += v[i];
        out[i] = sum;
    }
    out
}

/// `Sᵀ v`: entry `i` is `Σ_{j ≥ i} v_j`.
fn suffix(v: &[f64; 4]) -> [f64; 4] {
    let mut out = *v;
    for i in (0..3).rev() {
        out[i] += out[i + 1];
    }
    out
}

/// `Sᵀ X S`: entry `(i, m)` is `Σ_{j ≥ i, k ≥ m} X_jk`.
fn suffix_both(x: &[[f64; 4]; 4]) -> [[f64; 4]; 4] {
    let mut out = *x;
    for i in (0..3).rev() {
        for k in 0..4 {
            out[i][k] += out[i + 1][k];
        }
    }
    for row in &mut out {
        *row = suffix(row);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The pass on all eight derivative components, none left out.
    struct FullDuals;

    impl Pass for FullDuals {
        type Q = Dual<8>;
        type V = Dual<8>;
        type T = Dual<8>;
    }

    /// The Jacobian pass on `Head` and `Tail` gives the numbers of the pass on full
    /// 8-component duals (`==`: the same bits but for the sign of a zero), at random states
    /// and at upright and still (where sines and velocities are exactly 0).
    #[test]
    fn jacobian_pass_is_the_full_duals() {
        let robot = FourLink::default();
        let mut r = crate::rng::stream(8, &[]);
        let mut states = vec![[0.0; 8]];
        for _ in 0..2000 {
            states.push([0; 8].map(|_| 3.0 * (2.0 * r.uniform() - 1.0)));
        }
        for x in states {
            let qdd = [0; 4].map(|_| 5.0 * r.normal());
            let q = [0, 1, 2, 3].map(|i| Dual::<4>::var(x[i], i));
            let qd = [0, 1, 2, 3].map(|i| Tail(Dual::<4>::var(x[4 + i], i)));
            let trig = robot.trig(&q).map(|(s, c)| (Head(s), Head(c)));
            let fast = robot.rnea_at::<Derivatives>(&trig, &qd, &qdd, robot.gravity);
            let q8 = [0, 1, 2, 3].map(|i| Dual::<8>::var(x[i], i));
            let qd8 = [0, 1, 2, 3].map(|i| Dual::<8>::var(x[4 + i], 4 + i));
            let slow = robot.rnea_at::<FullDuals>(&robot.trig(&q8), &qd8, &qdd, robot.gravity);
            for (a, b) in fast.iter().zip(&slow) {
                assert!(a.v == b.v && a.d == b.d, "{x:?}: {a:?} against {b:?}");
            }
        }
    }

    /// The Lagrangian's closed-form Jacobians are the dual pass's up to rounding, at random
    /// states and torques and at upright and still.
    #[test]
    fn closed_form_jacobians_are_the_dual_pass() {
        let robot = FourLink::default();
        let mut r = crate::rng::stream(10, &[]);
        let mut states = vec![(SVector::<f64, 8>::zeros(), SVector::<f64, 4>::zeros())];
        for _ in 0..2000 {
            let x = SVector::<f64, 8>::from_fn(|i, _| {
                (if i < 4 { 3.0 } else { 6.0 }) * (2.0 * r.uniform() - 1.0)
            });
            let u = SVector::<f64, 4>::from_fn(|_, _| 200.0 * r.normal());
            states.push((x, u));
        }
        for (x, u) in states {
            let (f0, a0, b0) = robot.xdot_and_jacobians(&x, &u);
            let (f1, a1, b1) = robot.xdot_and_jacobians_closed(&x, &u);
            let rel = |p: &[f64], q: &[f64]| {
                let scale = p.iter().fold(1.0f64, |s, v| s.max(v.abs()));
                p.iter()
                    .zip(q)
                    .fold(0.0f64, |s, (a, b)| s.max((a - b).abs()))
                    / scale
            };
            let e = rel(f0.as_slice(), f1.as_slice())
                .max(rel(a0.as_slice(), a1.as_slice()))
                .max(rel(b0.as_slice(), b1.as_slice()));
            assert!(e < 1e-11, "{x:?}, {u:?}: {e:e}");
        }
    }

    /// The state derivatives of four states side by side are each state's alone, bit for
    /// bit, at random states and at upright and still, with either sine.
    #[test]
    fn lanes_are_one_at_a_time_to_the_bit() {
        for sine in [Sine::Libm, Sine::Portable] {
            lanes_are_one_at_a_time_with(sine);
        }
    }

    fn lanes_are_one_at_a_time_with(sine: Sine) {
        let robot = FourLink {
            sine,
            ..FourLink::default()
        };
        let mut r = crate::rng::stream(9, &[]);
        let mut draw = |scale: f64| SVector::<f64, 8>::from_fn(|_, _| scale * r.normal());
        for round in 0..2000 {
            let mut x: [SVector<f64, 8>; LANES] = std::array::from_fn(|_| draw(1.5));
            let u: [SVector<f64, 4>; LANES] =
                std::array::from_fn(|_| draw(100.0).fixed_rows::<4>(0).into_owned());
            if round == 0 {
                x[1] = SVector::zeros();
            }
            let lanes = robot.xdot_lanes(&x, &u);
            for l in 0..LANES {
                let one = robot.xdot(&x[l], &u[l]);
                assert_eq!(
                    lanes[l].map(f64::to_bits),
                    one.map(f64::to_bits),
                    "lane {l} of round {round}, {sine:?}"
                );
            }
        }
    }

    /// The specialised mass matrix is the Newton-Euler pass's, bit for bit, at random
    /// postures and at upright (where sines are exactly 0).
    #[test]
    fn mass_matrix_is_rnea_to_the_bit() {
        let robot = FourLink::default();
        let mut r = crate::rng::stream(7, &[]);
        let mut postures = vec![[0.0; 4]];
        for _ in 0..2000 {
            postures.push([0, 1, 2, 3].map(|_| 3.0 * (2.0 * r.uniform() - 1.0)));
        }
        for q in postures {
            let trig = robot.trig(&q);
            let fast = robot.mass_matrix_at(&trig);
            let lanes = robot.mass_columns(&robot.arms(&trig));
            assert_eq!(
                fast.map(|r| r.map(f64::to_bits)),
                lanes.map(|r| r.map(f64::to_bits))
            );
            let slow = robot.mass_matrix_by_rnea(&trig);
            for i in 0..4 {
                for j in 0..4 {
                    assert_eq!(
                        fast[i][j].to_bits(),
                        slow[i][j].to_bits(),
                        "{q:?} ({i}, {j})"
                    );
                }
            }
        }
    }
}
