//! The paper's numbers (Rückert, Neumann, Toussaint, Maass 2013), one table keyed by
//! experiment: every summary and report that puts the paper beside pmp reads them here.

use serde::{Deserialize, Serialize};

/// One number or finding the paper reports.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Reported {
    /// The experiment's key in [`TABLE`].
    pub experiment: String,
    /// What the paper reports, as printed.
    pub reported: String,
    /// Where: section and figure.
    pub source: String,
}

/// `(key, as printed, where)`.
pub const TABLE: &[(&str, &str, &str)] = &[
    // Section 4.1, the via-point task.
    (
        "via-point/fig3/pmp-optimal",
        "1173 ± 596",
        "section 4.1.1, Figure 3 (1000 roll-outs)",
    ),
    (
        "via-point/fig3/dmp-optimal",
        "1286 ± 556",
        "section 4.1.1, Figure 3 (1000 roll-outs)",
    ),
    ("via-point/fig3/test", "t-test p < 1e-3", "section 4.1.1"),
    (
        "via-point/fig4a/pmp-cma",
        "639.6 ± 0.01",
        "section 4.1.2, Figure 4A (15 runs)",
    ),
    (
        "via-point/fig4a/dmp-cma",
        "657.5 ± 0.18",
        "section 4.1.2, Figure 4A (15 runs)",
    ),
    (
        "via-point/fig4a/dmp-pi2",
        "worse than CMA-ES",
        "section 4.1.2, Figure 4A",
    ),
    (
        "via-point/fig4b/pmp-cma",
        "1034 ± 1.46",
        "section 4.1.2, Figure 4B (15 runs, 20 roll-outs per evaluation)",
    ),
    (
        "via-point/fig4b/dmp-cma",
        "1876 ± 131",
        "section 4.1.2, Figure 4B (15 runs, 20 roll-outs per evaluation)",
    ),
    (
        "via-point/fig4b/dmp-pi2",
        "worse than CMA-ES",
        "section 4.1.2, Figure 4B",
    ),
    ("via-point/speed", "PMP ≈ 10x faster", "section 4.1.2"),
    (
        "via-point/best/pmp",
        "1190 ± 584",
        "section 4.1.2 (best learned, 1000 roll-outs)",
    ),
    (
        "via-point/best/dmp",
        "1478 ± 837",
        "section 4.1.2 (best learned, 1000 roll-outs)",
    ),
    (
        "via-point/fig5/pmp",
        "passes the via-point",
        "section 4.1.3, Figure 5",
    ),
    (
        "via-point/fig5/dmp",
        "does not pass the via-point",
        "section 4.1.3, Figure 5",
    ),
    // Section 4.2, the balancing robot.
    ("balance/baseline/linear", "fails", "section 4.2"),
    ("balance/baseline/extrinsic", "fails", "section 4.2"),
    (
        "balance/fig9/pmp-cma",
        "451 ± 212 (20 runs)",
        "section 4.2.2, Figure 9",
    ),
    (
        "balance/fig9/dmp-cma",
        "993 ± 449 (20 runs)",
        "section 4.2.2, Figure 9",
    ),
    (
        "balance/fig9/dmp-pi2",
        "always fell",
        "section 4.2.2, Figure 9",
    ),
    (
        "balance/fig9/speed",
        "PMP ≥ 10x faster to good policies",
        "section 4.2.2, Figure 9",
    ),
    (
        "balance/fig12/pmp-m",
        "starts worse than the PMP, catches up, ends at the same cost (20 runs)",
        "section 4.2.4, Figure 12",
    ),
    (
        "balance/fig12/pmp-m-vs-dmp",
        "PMP-M beats DMP-CMA in learning speed and final cost",
        "section 4.2.4, Figure 12",
    ),
    (
        "balance/fig13/pmp-cma",
        "227 ± 112 (20 runs)",
        "section 4.2.6, Figure 13",
    ),
    (
        "balance/fig13/dmp-cma",
        "720 ± 323 (20 runs)",
        "section 4.2.6, Figure 13",
    ),
    (
        "balance/fig13/dmp-pi2",
        "could not find good policies",
        "section 4.2.6, Figure 13",
    ),
    (
        "balance/fig7/pmp",
        "best PMP 307 (100 roll-outs); variance dips at the via-point",
        "section 4.2.1, Figures 7 and 8",
    ),
    (
        "balance/fig7/dmp",
        "best DMP 568 (100 roll-outs); variance shows no dip",
        "section 4.2.1, Figures 7 and 8",
    ),
    (
        "balance/fig10/pmp",
        "all of {3, 2.5, 2, 1.5, 1, 0.5, 0, −0.2, −0.4, −0.6}",
        "section 4.2.3, Figure 10",
    ),
    (
        "balance/fig10/dmp",
        "only [−0.2, 1]",
        "section 4.2.3, Figure 10",
    ),
    (
        "balance/fig11/pmp",
        "[−0.6, 0.5]",
        "section 4.2.3, Figure 11",
    ),
    (
        "balance/fig11/dmp",
        "only 0 and −0.2",
        "section 4.2.3, Figure 11",
    ),
];

/// Table 1 without noise, as printed: (mean, std) of d¹, g¹, log r¹ (2), log h¹.
pub const TABLE1_NO_NOISE: [(&str, &str); 5] = [
    ("0.29", "0.01"),
    ("-0.27", "0.03"),
    ("4.08", "4.18"),
    ("-0.8", "-0.77"),
    ("-3.05", "-4"),
];

/// Table 1 with noise σ = 20, as printed.
pub const TABLE1_NOISE: [(&str, &str); 5] = [
    ("0.29", "0.01"),
    ("-0.23", "0.05"),
    ("4.93", "5.29"),
    ("-0.31", "-0.12"),
    ("-2.85", "-3"),
];

/// What the paper reports for `experiment`, if the table has it.
pub fn reported(experiment: &str) -> Option<Reported> {
    TABLE
        .iter()
        .find(|(k, _, _)| *k == experiment)
        .map(|(k, r, s)| Reported {
            experiment: k.to_string(),
            reported: r.to_string(),
            source: s.to_string(),
        })
}

/// The printed value for `experiment` (a report's "paper" column), "—" where the paper
/// reports none.
pub fn value(experiment: &str) -> String {
    reported(experiment).map_or_else(|| "—".into(), |r| r.reported)
}

#[cfg(test)]
mod tests {
    #[test]
    fn every_key_is_unique() {
        let mut keys: Vec<&str> = super::TABLE.iter().map(|r| r.0).collect();
        keys.sort();
        let n = keys.len();
        keys.dedup();
        assert_eq!(keys.len(), n);
    }
}
