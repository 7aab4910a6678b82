//! Forward-mode automatic differentiation: dual numbers with `N` derivative components.
//!
//! The robot's dynamics are written once, generic over [`Scalar`]; evaluated on `f64`
//! they simulate, evaluated on [`Dual`] they also return their exact Jacobians (no
//! finite differences), which the tests check against numerical differences.

// Index loops over the derivative components read as the formulas they implement.
#![allow(clippy::needless_range_loop)]

use super::lanes::Lanes;
use super::sine::Sine;
use std::ops::{Add, Div, Mul, Neg, Sub};

/// The numbers the dynamics can be evaluated on.
pub trait Scalar:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Mul<f64, Output = Self>
{
    /// A constant.
    fn cst(v: f64) -> Self;
    /// Sine.
    fn sin(self) -> Self;
    /// Cosine.
    fn cos(self) -> Self;
    /// `(sin, cos)` by the given [`Sine`].
    fn sin_cos_by(self, sine: Sine) -> (Self, Self);
    /// [`Self::sin_cos_by`] of four numbers (the robot's four link angles), each the same
    /// as alone; the portable sine computes them side by side.
    #[inline]
    fn sin_cos4_by(v: [Self; 4], sine: Sine) -> [(Self, Self); 4] {
        v.map(|x| x.sin_cos_by(sine))
    }
}

/// The four values' sines and cosines by `sine`, side by side where it is portable.
#[inline]
fn values_sin_cos4(v: [f64; 4], sine: Sine) -> [(f64, f64); 4] {
    match sine {
        Sine::Libm => {
            let (s, c) = super::sine::libm_sin_cos4(v);
            std::array::from_fn(|i| (s[i], c[i]))
        }
        Sine::Portable => {
            let (s, c) = super::sine::sin_cos_lanes(Lanes(v));
            std::array::from_fn(|i| (s.0[i], c.0[i]))
        }
    }
}

impl Scalar for f64 {
    #[inline]
    fn cst(v: f64) -> Self {
        v
    }
    #[inline]
    fn sin(self) -> Self {
        f64::sin(self)
    }
    #[inline]
    fn cos(self) -> Self {
        f64::cos(self)
    }
    #[inline]
    fn sin_cos_by(self, sine: Sine) -> (Self, Self) {
        match sine {
            Sine::Libm => super::sine::libm_sin_cos(self),
            Sine::Portable => super::sine::sin_cos(self),
        }
    }
    #[inline]
    fn sin_cos4_by(v: [f64; 4], sine: Sine) -> [(f64, f64); 4] {
        values_sin_cos4(v, sine)
    }
}

/// Lanes of several independent evaluations: libm lane by lane, or the portable sine
/// side by side.
impl Scalar for Lanes {
    #[inline]
    fn cst(v: f64) -> Self {
        Self::splat(v)
    }
    #[inline]
    fn sin(self) -> Self {
        self.map(f64::sin)
    }
    #[inline]
    fn cos(self) -> Self {
        self.map(f64::cos)
    }
    #[inline]
    fn sin_cos_by(self, sine: Sine) -> (Self, Self) {
        match sine {
            Sine::Libm => super::sine::libm_sin_cos_lanes(self),
            Sine::Portable => super::sine::sin_cos_lanes(self),
        }
    }
    #[inline]
    fn sin_cos4_by(v: [Self; 4], sine: Sine) -> [(Self, Self); 4] {
        let mut out = [(Self::default(), Self::default()); 4];
        for i in 0..4 {
            out[i] = v[i].sin_cos_by(sine);
        }
        out
    }
}

/// A dual number `v + Σ_i d_i ε_i`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dual<const N: usize> {
    /// The value.
    pub v: f64,
    /// The derivatives.
    pub d: [f64; N],
}

impl<const N: usize> Dual<N> {
    /// The `i`-th input variable with value `v`.
    pub fn var(v: f64, i: usize) -> Self {
        let mut d = [0.0; N];
        d[i] = 1.0;
        Self { v, d }
    }
}

impl<const N: usize> Add for Dual<N> {
    type Output = Self;
    #[inline]
    fn add(self, o: Self) -> Self {
        let mut d = self.d;
        for (a, b) in d.iter_mut().zip(o.d) {
            *a += b;
        }
        Self { v: self.v + o.v, d }
    }
}

impl<const N: usize> Sub for Dual<N> {
    type Output = Self;
    #[inline]
    fn sub(self, o: Self) -> Self {
        let mut d = self.d;
        for (a, b) in d.iter_mut().zip(o.d) {
            *a -= b;
        }
        Self { v: self.v - o.v, d }
    }
}

impl<const N: usize> Mul for Dual<N> {
    type Output = Self;
    #[inline]
    fn mul(self, o: Self) -> Self {
        let mut d = [0.0; N];
        for i in 0..N {
            d[i] = self.d[i] * o.v + self.v * o.d[i];
        }
        Self { v: self.v * o.v, d }
    }
}

impl<const N: usize> Mul<f64> for Dual<N> {
    type Output = Self;
    #[inline]
    fn mul(self, o: f64) -> Self {
        let mut d = self.d;
        for a in d.iter_mut() {
            *a *= o;
        }
        Self { v: self.v * o, d }
    }
}

impl<const N: usize> Div for Dual<N> {
    type Output = Self;
    #[inline]
    fn div(self, o: Self) -> Self {
        let inv = 1.0 / o.v;
        let mut d = [0.0; N];
        for i in 0..N {
            d[i] = (self.d[i] - self.v * inv * o.d[i]) * inv;
        }
        Self { v: self.v * inv, d }
    }
}

impl<const N: usize> Neg for Dual<N> {
    type Output = Self;
    #[inline]
    fn neg(self) -> Self {
        self * -1.0
    }
}

impl<const N: usize> Scalar for Dual<N> {
    #[inline]
    fn cst(v: f64) -> Self {
        Self { v, d: [0.0; N] }
    }
    #[inline]
    fn sin(self) -> Self {
        self.sin_cos_by(Sine::Libm).0
    }
    #[inline]
    fn cos(self) -> Self {
        self.sin_cos_by(Sine::Libm).1
    }
    /// [`Self::sin`] and [`Self::cos`] from the value's sine and cosine by `sine`.
    #[inline]
    fn sin_cos_by(self, sine: Sine) -> (Self, Self) {
        self.with_sin_cos(self.v.sin_cos_by(sine))
    }
    #[inline]
    fn sin_cos4_by(v: [Self; 4], sine: Sine) -> [(Self, Self); 4] {
        let sc = values_sin_cos4(v.map(|x| x.v), sine);
        std::array::from_fn(|i| v[i].with_sin_cos(sc[i]))
    }
}

impl<const N: usize> Dual<N> {
    /// `(sin, cos)` of this number given its value's `(s, c)`: the derivatives `c d` and
    /// `−s d`.
    #[inline]
    pub fn with_sin_cos(self, (s, c): (f64, f64)) -> (Self, Self) {
        let (mut ds, mut dc) = (self.d, self.d);
        let minus_s = -s;
        for (a, b) in ds.iter_mut().zip(dc.iter_mut()) {
            *a *= c;
            *b *= minus_s;
        }
        (Self { v: s, d: ds }, Self { v: c, d: dc })
    }
}

/// A [`Dual<8>`] whose derivatives with respect to its last four inputs are exactly zero:
/// only the first four are carried (the robot's angles' sines and cosines).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Head(pub Dual<4>);

/// A [`Dual<8>`] whose derivatives with respect to its first four inputs are exactly zero:
/// only the last four are carried (the robot's angular velocities).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Tail(pub Dual<4>);

// The mixed operations below compute every carried component with the same operations
// as the full 8-component ones, whose terms with a known-zero factor are left out: the
// same numbers, up to the sign of a zero (test `halves_are_full_duals_to_the_bit`).

impl<const N: usize> Default for Dual<N> {
    fn default() -> Self {
        Dual::cst(0.0)
    }
}

impl Neg for Head {
    type Output = Head;
    #[inline]
    fn neg(self) -> Head {
        Head(-self.0)
    }
}

impl Mul<f64> for Head {
    type Output = Head;
    #[inline]
    fn mul(self, o: f64) -> Head {
        Head(self.0 * o)
    }
}

impl Add for Tail {
    type Output = Tail;
    #[inline]
    fn add(self, o: Tail) -> Tail {
        Tail(self.0 + o.0)
    }
}

impl Mul for Tail {
    type Output = Tail;
    #[inline]
    fn mul(self, o: Tail) -> Tail {
        Tail(self.0 * o.0)
    }
}

impl Mul<Head> for Tail {
    type Output = Dual<8>;
    #[inline]
    fn mul(self, o: Head) -> Dual<8> {
        let (a, b) = (self.0, o.0);
        let mut d = [0.0; 8];
        for i in 0..4 {
            d[i] = a.v * b.d[i];
            d[4 + i] = a.d[i] * b.v;
        }
        Dual { v: a.v * b.v, d }
    }
}

impl Mul<Dual<8>> for Head {
    type Output = Dual<8>;
    #[inline]
    fn mul(self, o: Dual<8>) -> Dual<8> {
        let a = self.0;
        let mut d = [0.0; 8];
        for i in 0..4 {
            d[i] = a.d[i] * o.v + a.v * o.d[i];
            d[4 + i] = a.v * o.d[4 + i];
        }
        Dual { v: a.v * o.v, d }
    }
}

impl Sub<Dual<8>> for Head {
    type Output = Dual<8>;
    #[inline]
    fn sub(self, o: Dual<8>) -> Dual<8> {
        let a = self.0;
        let mut d = [0.0; 8];
        for i in 0..4 {
            d[i] = a.d[i] - o.d[i];
            d[4 + i] = -o.d[4 + i];
        }
        Dual { v: a.v - o.v, d }
    }
}

impl<const N: usize> Add<f64> for Dual<N> {
    type Output = Self;
    #[inline]
    fn add(self, o: f64) -> Self {
        Self {
            v: self.v + o,
            d: self.d,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `Head` and `Tail` as the full dual numbers they stand for.
    fn full(front: Option<Dual<4>>, back: Option<Dual<4>>) -> Dual<8> {
        let mut d = [0.0; 8];
        let v = front.or(back).expect("one half").v;
        if let Some(h) = front {
            d[..4].copy_from_slice(&h.d);
        }
        if let Some(t) = back {
            d[4..].copy_from_slice(&t.d);
        }
        Dual { v, d }
    }

    /// Every mixed operation gives the full 8-component operation's numbers (`==`: the
    /// same bits, but for the sign of a zero).
    #[test]
    fn halves_are_full_duals_to_the_bit() {
        let mut r = crate::rng::stream(11, &[]);
        let half = |r: &mut crate::rng::Rng| Dual::<4> {
            v: r.normal(),
            d: [0; 4].map(|_| if r.uniform() < 0.2 { 0.0 } else { r.normal() }),
        };
        for _ in 0..2000 {
            let (h, t, t2) = (Head(half(&mut r)), Tail(half(&mut r)), Tail(half(&mut r)));
            let x = Dual::<8> {
                v: r.normal(),
                d: [0; 8].map(|_| r.normal()),
            };
            let (fh, ft, ft2) = (
                full(Some(h.0), None),
                full(None, Some(t.0)),
                full(None, Some(t2.0)),
            );
            let c = r.normal();
            let same = |a: Dual<8>, b: Dual<8>| {
                assert!(
                    a.v == b.v && a.d.iter().zip(b.d).all(|(x, y)| *x == y),
                    "{a:?} {b:?}"
                )
            };
            same(full(Some((-h).0), None), -fh);
            same(full(Some((h * c).0), None), fh * c);
            same(full(None, Some((t + t2).0)), ft + ft2);
            same(full(None, Some((t * t2).0)), ft * ft2);
            same(t * h, ft * fh);
            same(h * x, fh * x);
            same(h - x, fh - x);
            same(x + c, x + Dual::cst(c));
        }
    }

    #[test]
    fn derivatives_of_a_composite_function() {
        // f(x, y) = sin(x y) / (1 + x), at (0.7, -1.3)
        let (x, y) = (Dual::<2>::var(0.7, 0), Dual::<2>::var(-1.3, 1));
        let f = (x * y).sin() / (Dual::cst(1.0) + x);
        let g = |x: f64, y: f64| (x * y).sin() / (1.0 + x);
        let h = 1e-6;
        let dx = (g(0.7 + h, -1.3) - g(0.7 - h, -1.3)) / (2.0 * h);
        let dy = (g(0.7, -1.3 + h) - g(0.7, -1.3 - h)) / (2.0 * h);
        assert!((f.v - g(0.7, -1.3)).abs() < 1e-15);
        assert!((f.d[0] - dx).abs() < 1e-8 && (f.d[1] - dy).abs() < 1e-8);
    }
}
