//! The tests of significance the reports use: Welch's and the paired t test on roll-out
//! costs, and the Mann-Whitney U test on runs (whose costs are heavy-tailed: a fall costs
//! up to 5e6), each with a two-sided p by the normal approximation.

use crate::output::mean_std;

/// The standard normal upper tail `P(Z > z)`, by the complementary error function
/// (Numerical Recipes' `erfcc`, relative error below 1.2e-7).
pub fn normal_tail(z: f64) -> f64 {
    let x = z.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.5 * x);
    let poly = -x * x - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let erfc = t * poly.exp();
    if z >= 0.0 {
        0.5 * erfc
    } else {
        1.0 - 0.5 * erfc
    }
}

/// Welch's two-sample t statistic of `b - a` and its two-sided p-value (normal
/// approximation: with 1000 roll-outs per side the t distribution has about 2000
/// degrees of freedom).
pub fn welch(a: &[f64], b: &[f64]) -> (f64, f64) {
    let (ma, sa) = mean_std(a);
    let (mb, sb) = mean_std(b);
    let se = (sa * sa / a.len() as f64 + sb * sb / b.len() as f64).sqrt();
    let t = (mb - ma) / se;
    (t, 2.0 * normal_tail(t.abs()))
}

/// The Mann-Whitney U test of `a` against `b` (ranks, ties averaged): the z statistic of
/// U (positive when `b` tends to be larger) and its two-sided p-value by the normal
/// approximation with the tie correction. It suits a few runs of heavy-tailed costs (a
/// fall costs up to 5e6), where a t-test is dominated by the falls.
pub fn mann_whitney(a: &[f64], b: &[f64]) -> (f64, f64) {
    let (_, z, p) = mann_whitney_u(a, b);
    (z, p)
}

/// [`mann_whitney`] with its U statistic first: the pairs `(a_i, b_j)` in which `a_i` is
/// the lower, ties counted half.
pub fn mann_whitney_u(a: &[f64], b: &[f64]) -> (f64, f64, f64) {
    let mut all: Vec<(f64, bool)> = a
        .iter()
        .map(|&x| (x, false))
        .chain(b.iter().map(|&x| (x, true)))
        .collect();
    all.sort_by(|x, y| x.0.total_cmp(&y.0));
    let n = all.len();
    let (mut rank_b, mut ties) = (0.0, 0.0);
    let mut i = 0;
    while i < n {
        let mut j = i;
        while j + 1 < n && all[j + 1].0 == all[i].0 {
            j += 1;
        }
        let r = 0.5 * ((i + 1) + (j + 1)) as f64;
        let t = (j - i + 1) as f64;
        ties += t * t * t - t;
        rank_b += all[i..=j].iter().filter(|x| x.1).count() as f64 * r;
        i = j + 1;
    }
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let u = rank_b - nb * (nb + 1.0) / 2.0;
    let nn = na + nb;
    let var = na * nb / 12.0 * ((nn + 1.0) - ties / (nn * (nn - 1.0)));
    let z = (u - na * nb / 2.0) / var.sqrt();
    (u, z, 2.0 * normal_tail(z.abs()))
}

/// A p-value for a report: `< 1e-300` where it underflows.
pub fn p_value(p: f64) -> String {
    if p < 1e-300 {
        "< 1e-300".into()
    } else {
        format!("{p:.1e}")
    }
}

/// The paired t statistic of `b - a` (the same noise seeds) and its two-sided p-value.
pub fn paired(a: &[f64], b: &[f64]) -> (f64, f64) {
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| y - x).collect();
    let (m, s) = mean_std(&d);
    let t = m / (s / (d.len() as f64).sqrt());
    (t, 2.0 * normal_tail(t.abs()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against a table value: samples {1..5} and {6..10} separate completely, U = 25 of
    /// 25, z = 2.61 (normal approximation, no ties), p = 0.009.
    #[test]
    fn mann_whitney_matches_the_textbook_value() {
        let a = [1.0, 2.0, 3.0, 4.0, 5.0];
        let b = [6.0, 7.0, 8.0, 9.0, 10.0];
        let (z, p) = mann_whitney(&a, &b);
        assert!((z - 2.611).abs() < 1e-3, "{z}");
        assert!((p - 0.00902).abs() < 1e-4, "{p}");
        let (z2, _) = mann_whitney(&b, &a);
        assert!((z2 + z).abs() < 1e-12);
        // U counts the pairs in which the first sample is lower, ties half.
        assert_eq!(mann_whitney_u(&a, &b).0, 25.0);
        assert_eq!(mann_whitney_u(&b, &a).0, 0.0);
        assert_eq!(mann_whitney_u(&[1.0, 2.0], &[2.0, 0.5]).0, 1.5);
    }

    #[test]
    fn normal_tail_matches_known_values() {
        // P(Z > 1.96) = 0.0249979, P(Z > 3.29) = 5.0e-4, P(Z > 0) = 0.5.
        assert!((normal_tail(1.96) - 0.024_997_9).abs() < 1e-6);
        assert!((normal_tail(3.290_527) - 5.0e-4).abs() < 1e-7);
        assert!((normal_tail(0.0) - 0.5).abs() < 1e-7);
        assert!((normal_tail(-1.0) - (1.0 - normal_tail(1.0))).abs() < 1e-12);
    }

    #[test]
    fn paired_t_sees_a_shift_that_welch_misses_in_noise() {
        let a: Vec<f64> = (0..200).map(|i| ((i * 7919) % 1000) as f64).collect();
        let b: Vec<f64> = a
            .iter()
            .map(|x| x + 5.0 + ((*x as usize) % 3) as f64)
            .collect();
        let (tp, pp) = paired(&a, &b);
        let (_, pw) = welch(&a, &b);
        assert!(tp > 10.0 && pp < 1e-10, "{tp} {pp}");
        assert!(pw > 0.01, "{pw}");
    }
}
