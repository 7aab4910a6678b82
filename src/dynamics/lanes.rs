//! Several independent evaluations side by side: [`Lanes`] holds one number of each of
//! [`LANES`] of them, and its arithmetic is lane by lane, so that a plant written for
//! `f64` computes on it the same numbers at each lane as it would one at a time (IEEE
//! operations, no fused multiply-adds: Rust never fuses unasked), in one vector
//! instruction for four where the build has AVX.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// The number of lanes: four `f64`, one AVX register.
pub const LANES: usize = 4;

/// One number per lane.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Lanes(pub [f64; LANES]);

impl Lanes {
    /// The same number in every lane.
    #[inline]
    pub fn splat(v: f64) -> Self {
        Self([v; LANES])
    }

    /// `f` of every lane.
    #[inline]
    pub fn map(self, f: impl Fn(f64) -> f64) -> Self {
        Self(self.0.map(f))
    }

    /// The lanes of `v[l]`, lane `l` from `v[l]`.
    #[inline]
    pub fn gather(v: impl Fn(usize) -> f64) -> Self {
        Self([v(0), v(1), v(2), v(3)])
    }
}

macro_rules! lanewise {
    ($tr:ident, $f:ident, $op:tt) => {
        impl $tr for Lanes {
            type Output = Self;
            #[inline]
            fn $f(self, o: Self) -> Self {
                let (a, b) = (self.0, o.0);
                Self([a[0] $op b[0], a[1] $op b[1], a[2] $op b[2], a[3] $op b[3]])
            }
        }
        impl $tr<f64> for Lanes {
            type Output = Self;
            #[inline]
            fn $f(self, o: f64) -> Self {
                let a = self.0;
                Self([a[0] $op o, a[1] $op o, a[2] $op o, a[3] $op o])
            }
        }
    };
}

lanewise!(Add, add, +);
lanewise!(Sub, sub, -);
lanewise!(Mul, mul, *);
lanewise!(Div, div, /);

impl Neg for Lanes {
    type Output = Self;
    #[inline]
    fn neg(self) -> Self {
        let a = self.0;
        Self([-a[0], -a[1], -a[2], -a[3]])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every operation is the scalar one at every lane, bit for bit, signed zeros,
    /// infinities and NaNs included.
    #[test]
    fn lanes_compute_what_scalars_compute() {
        let specials = [
            0.0,
            -0.0,
            1.0,
            -2.5,
            1e-310,
            f64::INFINITY,
            f64::NAN,
            3.7e300,
        ];
        let mut r = crate::rng::stream(11, &[]);
        let mut values: Vec<f64> = specials.to_vec();
        values.extend((0..400).map(|_| 10.0 * r.normal()));
        let same = |a: f64, b: f64| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
        for w in values.windows(8) {
            let a = Lanes([w[0], w[1], w[2], w[3]]);
            let b = Lanes([w[4], w[5], w[6], w[7]]);
            let s = w[5];
            for l in 0..LANES {
                let (x, y) = (a.0[l], b.0[l]);
                assert!(same((a + b).0[l], x + y));
                assert!(same((a - b).0[l], x - y));
                assert!(same((a * b).0[l], x * y));
                assert!(same((a / b).0[l], x / y));
                assert!(same((a * s).0[l], x * s));
                assert!(same((a + s).0[l], x + s));
                assert!(same((-a).0[l], -x));
            }
        }
    }
}
