//! The robot's sines and cosines: glibc's ([`Sine::Libm`], the default, with which every
//! published result was made) or pmp's own ([`Sine::Portable`]), which computes four lanes
//! at once.
//!
//! [`libm_sin_cos`] is glibc's `sincos` to the bit: written out in Rust ([`glibc`]) where the
//! build has fused multiply-adds, so that it inlines, and the platform's libm otherwise.
//!
//! [`sin_cos`] reduces `x` by multiples of π/2 (Cody and Waite's three-part constant, the
//! remainder carried as a sum of two numbers), evaluates Taylor polynomials of degree 17
//! (sine) and 18 (cosine) on [−π/4, π/4], and picks the quadrant. Plain IEEE operations
//! only (no fused multiply-adds, no tables), so each lane of [`sin_cos_lanes`] is the same
//! number as [`sin_cos`] of it. Beyond `|x| < 1e5`, and for non-finite `x`, it falls back
//! to libm (no posture of the robot comes near that).

use super::lanes::{LANES, Lanes};
use serde::{Deserialize, Serialize};

pub mod glibc;

/// Which sine and cosine a plant computes with.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Sine {
    /// glibc's `sin` and `cos` (the platform's libm where it is glibc): the default, with
    /// which every result so far was made.
    #[default]
    Libm,
    /// pmp's own (`dynamics::sine`): the same numbers on every platform, four lanes at once,
    /// within about an ulp of libm, so that every roll-out's last bits differ from libm's.
    Portable,
}

impl Sine {
    /// True for the default, [`Sine::Libm`] (settings leave it unwritten).
    pub fn is_libm(&self) -> bool {
        *self == Sine::Libm
    }
}

/// `(sin x, cos x)` by [`Sine::Libm`]: glibc's `sincos`, pmp's copy of it ([`glibc`])
/// where the build has FMA, the platform's libm otherwise.
#[inline]
pub fn libm_sin_cos(x: f64) -> (f64, f64) {
    #[cfg(all(target_arch = "x86_64", target_feature = "fma"))]
    {
        glibc::sin_cos(x)
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "fma")))]
    {
        (x.sin(), x.cos())
    }
}

/// [`libm_sin_cos`] of four numbers, side by side where the build has AVX2 and FMA
/// ([`glibc::sin_cos4`]): each the same as alone.
#[inline]
pub fn libm_sin_cos4(x: [f64; 4]) -> ([f64; 4], [f64; 4]) {
    #[cfg(all(target_arch = "x86_64", target_feature = "fma"))]
    {
        glibc::sin_cos4(x)
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "fma")))]
    {
        (x.map(f64::sin), x.map(f64::cos))
    }
}

/// [`libm_sin_cos`] of each lane.
#[inline]
pub fn libm_sin_cos_lanes(x: Lanes) -> (Lanes, Lanes) {
    let (s, c) = libm_sin_cos4(x.0);
    (Lanes(s), Lanes(c))
}

/// π/2 in three parts: `P1` and `P2` have 33 significant bits, so that `n P1` and `n P2`
/// are exact for `|n| < 2^20`; `P3` is the rest, rounded.
const P1: f64 = f64::from_bits(0x3FF9_21FB_5440_0000);
const P2: f64 = f64::from_bits(0x3DD0_B461_1A60_0000);
const P3: f64 = f64::from_bits(0x3BA3_198A_2E03_7073);
/// 2/π, rounded.
const FRAC_2_PI: f64 = std::f64::consts::FRAC_2_PI;
/// Adding and subtracting 1.5 · 2^52 rounds a number below 2^51 to the nearest integer
/// (ties to even), and leaves that integer's low bits in the sum's mantissa.
const SHIFTER: f64 = 6_755_399_441_055_744.0;
/// Where [`sin_cos`] hands over to libm.
const LIMIT: f64 = 1e5;

/// Taylor coefficients of `(sin r − r) / r³` in `z = r²`: `(−1)^(k+1) / (2k + 3)!`.
const S: [f64; 8] = [
    -1.0 / 6.0,
    1.0 / 120.0,
    -1.0 / 5_040.0,
    1.0 / 362_880.0,
    -1.0 / 39_916_800.0,
    1.0 / 6_227_020_800.0,
    -1.0 / 1_307_674_368_000.0,
    1.0 / 355_687_428_096_000.0,
];
/// Taylor coefficients of `(cos r − 1 + r²/2) / r⁴` in `z = r²`: `(−1)^k / (2k + 4)!`.
const C: [f64; 8] = [
    1.0 / 24.0,
    -1.0 / 720.0,
    1.0 / 40_320.0,
    -1.0 / 3_628_800.0,
    1.0 / 479_001_600.0,
    -1.0 / 87_178_291_200.0,
    1.0 / 20_922_789_888_000.0,
    -1.0 / 6_402_373_705_728_000.0,
];

/// `Σ_k p_k z^k` by Horner's rule.
#[inline(always)]
fn horner(p: &[f64; 8], z: f64) -> f64 {
    let mut acc = p[7];
    for k in (0..7).rev() {
        acc = acc * z + p[k];
    }
    acc
}

/// `(sin x, cos x)` for `|x| < LIMIT`, branch-free (the kernel of both forms).
#[inline(always)]
fn kernel(x: f64) -> (f64, f64) {
    // n = round(x 2/π), its low bits the quadrant.
    let shifted = x * FRAC_2_PI + SHIFTER;
    let quadrant = shifted.to_bits();
    let n = shifted - SHIFTER;
    // r = x − n π/2 as r_hi + r_lo: x − n P1 is exact; the subtraction of n P2 by Knuth's
    // two-sum, its error carried with n P3.
    let r1 = x - n * P1;
    let p2 = n * P2;
    let hi = r1 - p2;
    let back = r1 - hi;
    let err = (r1 - (hi + back)) + (back - p2);
    let lo = err - n * P3;
    let z = hi * hi;
    // sin(hi + lo) = hi + hi³ S(z) + lo cos(hi), the last term to first order.
    let s = hi + (hi * z * horner(&S, z) + lo * (1.0 - 0.5 * z));
    // cos(hi + lo) = 1 − z/2 + z² C(z) − lo sin(hi): 1 − z/2 rounded, its error kept.
    let half = 0.5 * z;
    let w = 1.0 - half;
    let c = w + (((1.0 - w) - half) + (z * z * horner(&C, z) - hi * lo));
    // The sine of a signed zero is that zero.
    let s = if x == 0.0 { x } else { s };
    // Quadrant q: (sin, cos) = (s, c), (c, −s), (−s, −c), (−c, s).
    let swap = quadrant & 1 == 1;
    let (a, b) = if swap { (c, s) } else { (s, c) };
    let sin_sign = (quadrant >> 1) & 1;
    let cos_sign = ((quadrant + 1) >> 1) & 1;
    (
        f64::from_bits(a.to_bits() ^ (sin_sign << 63)),
        f64::from_bits(b.to_bits() ^ (cos_sign << 63)),
    )
}

/// `(sin x, cos x)`, the same numbers on every platform (see the module's notes).
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if x.abs() < LIMIT {
        kernel(x)
    } else {
        (x.sin(), x.cos())
    }
}

/// [`sin_cos`] of each lane, four at once: lane `l` is `sin_cos(x.0[l])` to the bit.
#[inline]
pub fn sin_cos_lanes(x: Lanes) -> (Lanes, Lanes) {
    if x.0.iter().all(|v| v.abs() < LIMIT) {
        let mut s = [0.0; LANES];
        let mut c = [0.0; LANES];
        for l in 0..LANES {
            (s[l], c[l]) = kernel(x.0[l]);
        }
        (Lanes(s), Lanes(c))
    } else {
        let both = x.0.map(sin_cos);
        (Lanes(both.map(|p| p.0)), Lanes(both.map(|p| p.1)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The distance in ulps between two finite numbers of the same sign or near zero.
    fn ulps(a: f64, b: f64) -> u64 {
        let key = |v: f64| {
            let bits = v.to_bits() as i64;
            if bits < 0 { i64::MIN - bits } else { bits }
        };
        (key(a) - key(b)).unsigned_abs()
    }

    /// Within one ulp of libm (itself within about half an ulp of the truth) over the
    /// robot's range of angles and far beyond it, exact where the values are exact.
    #[test]
    fn portable_sine_is_within_an_ulp_of_libm() {
        let mut r = crate::rng::stream(21, &[]);
        let mut worst = 0;
        let mut same = 0usize;
        let n = 400_000;
        for i in 0..n {
            let x = match i % 4 {
                0 => 4.0 * r.normal(),
                1 => 100.0 * r.normal(),
                2 => 1e-3 * r.normal(),
                _ => (r.normal() * 2e4).round() * std::f64::consts::FRAC_PI_2 + 1e-9 * r.normal(),
            };
            let (s, c) = sin_cos(x);
            let (ds, dc) = (ulps(s, x.sin()), ulps(c, x.cos()));
            worst = worst.max(ds).max(dc);
            same += usize::from(ds == 0 && dc == 0);
        }
        assert!(worst <= 1, "{worst} ulps from libm");
        assert!(same > n / 2, "only {same} of {n} the same as libm");
        for x in [0.0, -0.0] {
            let (s, c) = sin_cos(x);
            assert_eq!((s.to_bits(), c), (x.to_bits(), 1.0));
        }
        for x in [f64::NAN, f64::INFINITY, -f64::INFINITY, 3e5, -1e300] {
            let (s, c) = sin_cos(x);
            let same = |a: f64, b: f64| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
            assert!(same(s, x.sin()) && same(c, x.cos()), "{x}");
        }
    }

    /// Each lane is the scalar function of it, bit for bit, with and without a lane
    /// beyond the kernel's range.
    #[test]
    fn portable_sine_lanes_are_the_scalar_one() {
        let mut r = crate::rng::stream(22, &[]);
        for i in 0..20_000 {
            let mut x = Lanes([0.0; LANES].map(|_| 5.0 * r.normal()));
            if i % 7 == 0 {
                x.0[i % LANES] = 2e5;
            }
            let (s, c) = sin_cos_lanes(x);
            for l in 0..LANES {
                let (s1, c1) = sin_cos(x.0[l]);
                assert_eq!(
                    (s.0[l].to_bits(), c.0[l].to_bits()),
                    (s1.to_bits(), c1.to_bits())
                );
            }
        }
    }
}
