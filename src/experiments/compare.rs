//! Trainings compared run by run (`pmp compare`): each run's best cost so far at given
//! budgets of episodes, its learned policy over fresh roll-outs and how often its last
//! episodes fell; over runs the mean ± std the paper reports with the median and range
//! beside it; between trainings the Mann-Whitney test (every comparison of the README's
//! Figure 12 and the PMP's sweep cap is one of these tables).
//!
//! A training is read from its results folder (`learning_curve.csv`, `summary.json`), or
//! from a per-run table this command wrote (`*_runs.csv`, as kept in `docs/data`), with the
//! step function of its best cost so far beside it (`*_best_so_far.csv`) for the figure.

use super::stats::{mann_whitney_u, p_value};
use super::train::TrainSummary;
use crate::output::{OutDir, mean_std, median, num};
use anyhow::{Context, Result, bail};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// An episode costing more than this counts as a fall in [`RunRow::late_falls`]: a fall
/// `k` steps before the end costs `20 k²` (eq. 6) in one roll-out of the ten averaged,
/// while balancing episodes cost 10-100.
pub const FALL_COST: f64 = 1e3;

/// Episodes at the end of a run whose falls [`RunRow::late_falls`] counts.
pub const LATE_EPISODES: usize = 100;

/// One training to compare: a label and where it is.
#[derive(Clone, Debug)]
pub struct Input {
    /// The name in tables, file names and the legend.
    pub label: String,
    /// A training's results folder or a `*_runs.csv` table.
    pub path: PathBuf,
}

/// One learning run of a training.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunRow {
    /// The run's index.
    pub run: usize,
    /// Its best cost so far at each budget (none where the run is shorter or the table
    /// does not say).
    pub best_at: Vec<Option<f64>>,
    /// The episode (1-based) of its best cost.
    pub best_episode: Option<usize>,
    /// Its learned policy's mean cost over fresh roll-outs.
    pub policy_mean: Option<f64>,
    /// In how many of those roll-outs it fell.
    pub policy_falls: Option<usize>,
    /// How many of its last [`LATE_EPISODES`] episodes cost more than [`FALL_COST`]
    /// (the balancing task only).
    pub late_falls: Option<usize>,
}

/// A training read for comparison.
#[derive(Clone, Debug, Serialize)]
pub struct Study {
    /// Its label.
    pub label: String,
    /// Where it was read from.
    pub source: String,
    /// Roll-outs per learned-policy assessment (none where unknown).
    pub policy_rollouts: Option<usize>,
    /// Every run.
    pub runs: Vec<RunRow>,
    /// Each run's best cost so far where it fell: `(run, episode, best)`; empty where
    /// the source keeps no curve.
    #[serde(skip)]
    pub steps: Vec<(usize, usize, f64)>,
}

/// Mean ± sample std, median and range of the values known.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Stats {
    /// Values known.
    pub n: usize,
    /// Their mean.
    pub mean: f64,
    /// Their sample standard deviation.
    pub std: f64,
    /// Their median.
    pub median: f64,
    /// The smallest.
    pub min: f64,
    /// The largest.
    pub max: f64,
}

impl Stats {
    /// The statistics of `xs` (none when empty).
    pub fn of(xs: &[f64]) -> Option<Self> {
        let median = median(xs)?;
        let (mean, std) = mean_std(xs);
        Some(Self {
            n: xs.len(),
            mean,
            std,
            median,
            min: xs.iter().copied().fold(f64::INFINITY, f64::min),
            max: xs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        })
    }
}

/// The Mann-Whitney test of the first training against another on one measure.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Test {
    /// Pairs (one run of each) in which the first training's value is lower, ties counted
    /// half: the U statistic.
    pub first_lower: f64,
    /// Pairs in all.
    pub pairs: usize,
    /// z of U, positive when the other training tends to be higher.
    pub z: f64,
    /// Two-sided p by the normal approximation with the tie correction.
    pub p: f64,
}

impl Test {
    fn of(first: &[f64], other: &[f64]) -> Option<Self> {
        if first.is_empty() || other.is_empty() {
            return None;
        }
        let (first_lower, z, p) = mann_whitney_u(first, other);
        Some(Self {
            first_lower,
            pairs: first.len() * other.len(),
            z,
            p,
        })
    }
}

/// One measure of every training, and each training after the first tested against it.
#[derive(Clone, Debug, Serialize)]
pub struct Measure {
    /// What is measured.
    pub name: String,
    /// Per training, in input order.
    pub stats: Vec<Option<Stats>>,
    /// Per training after the first: against the first.
    pub tests: Vec<Option<Test>>,
}

/// The comparison `pmp compare` writes.
#[derive(Clone, Debug, Serialize)]
pub struct Comparison {
    /// The budgets of episodes.
    pub budgets: Vec<usize>,
    /// The trainings.
    pub studies: Vec<Study>,
    /// Best so far at each budget, the learned policies, their falls and the late falls.
    pub measures: Vec<Measure>,
}

/// A training's per-run data (see the module's documentation for what it can read).
pub fn load(input: &Input, budgets: &[usize]) -> Result<Study> {
    let p = &input.path;
    if p.is_dir() {
        load_folder(input, budgets)
    } else if p.is_file() {
        load_table(input, budgets)
    } else {
        bail!(
            "{} is neither a training's results folder nor a runs table",
            p.display()
        )
    }
}

fn load_folder(input: &Input, budgets: &[usize]) -> Result<Study> {
    let dir = &input.path;
    let summary_file = dir.join("summary.json");
    let text = super::read_text(&summary_file, 1 << 28, "training summary")?;
    let summary: TrainSummary = serde_json::from_str(&text).with_context(|| {
        format!(
            "{} is not a training summary (is {} a training's results folder?)",
            summary_file.display(),
            dir.display()
        )
    })?;
    let curve_file = dir.join("learning_curve.csv");
    let mut reader = csv::Reader::from_path(&curve_file)
        .with_context(|| format!("cannot read {}", curve_file.display()))?;
    let mut costs: Vec<Vec<f64>> = vec![vec![]; summary.runs.len()];
    for (line, rec) in reader.records().enumerate() {
        let bad = || format!("{}, row {}", curve_file.display(), line + 2);
        let rec = rec.with_context(bad)?;
        let field = |i: usize| rec.get(i).with_context(bad);
        let run: usize = field(0)?.parse().with_context(bad)?;
        let cost: f64 = field(2)?.parse().with_context(bad)?;
        let Some(c) = costs.get_mut(run) else {
            bail!(
                "{}: run {run}, but the summary has {} runs",
                bad(),
                summary.runs.len()
            );
        };
        c.push(cost);
    }
    // Falls are the balancing task's; a via-point cost above FALL_COST is no fall.
    let balance = summary.task == super::TaskKind::Balance;
    let mut steps = vec![];
    let runs = summary
        .runs
        .iter()
        .map(|r| {
            let c = costs.get(r.run).map(Vec::as_slice).unwrap_or(&[]);
            let best = super::train::best_so_far(c);
            let mut last = f64::INFINITY;
            let mut best_episode = None;
            for (e, &b) in best.iter().enumerate() {
                if b < last {
                    steps.push((r.run, e + 1, b));
                    best_episode = Some(e + 1);
                    last = b;
                }
            }
            RunRow {
                run: r.run,
                best_at: budgets.iter().map(|&b| best.get(b - 1).copied()).collect(),
                best_episode,
                policy_mean: r.assessed.as_ref().map(|a| a.cost_mean),
                policy_falls: r.assessed.as_ref().map(|a| a.falls),
                late_falls: (balance && c.len() >= LATE_EPISODES).then(|| {
                    c[c.len() - LATE_EPISODES..]
                        .iter()
                        .filter(|&&x| x > FALL_COST || x.is_nan())
                        .count()
                }),
            }
        })
        .collect();
    Ok(Study {
        label: input.label.clone(),
        source: dir.display().to_string(),
        policy_rollouts: summary
            .runs
            .iter()
            .find_map(|r| r.assessed.as_ref().map(|a| a.rollouts)),
        runs,
        steps,
    })
}

/// The column of a runs table that starts with `prefix`, and the number after it.
fn column_with(header: &csv::StringRecord, prefix: &str) -> Option<(usize, Option<usize>)> {
    header.iter().position(|h| h.starts_with(prefix)).map(|i| {
        let rest = &header[i][prefix.len()..];
        let digits: String = rest.chars().take_while(char::is_ascii_digit).collect();
        (i, digits.parse().ok())
    })
}

/// A table cell (none where blank), naming `what` it should be when it is not.
fn parse<T: std::str::FromStr>(s: Option<&str>, what: &str) -> Result<Option<T>>
where
    T::Err: std::error::Error + Send + Sync + 'static,
{
    s.map(|s| s.parse().with_context(|| format!("{what} `{s}`")))
        .transpose()
}

fn load_table(input: &Input, budgets: &[usize]) -> Result<Study> {
    let file = &input.path;
    let mut reader =
        csv::Reader::from_path(file).with_context(|| format!("cannot read {}", file.display()))?;
    let header = reader
        .headers()
        .with_context(|| format!("cannot read {}", file.display()))?
        .clone();
    if header.get(0) != Some("run") {
        bail!(
            "{} is not a runs table: its first column is not `run` (pass a training's results folder or a *_runs.csv that pmp compare wrote)",
            file.display()
        );
    }
    let at: Vec<Option<usize>> = budgets
        .iter()
        .map(|b| header.iter().position(|h| h == format!("best_at_{b}")))
        .collect();
    let col = |name: &str| header.iter().position(|h| h == name);
    let best_episode = col("best_episode");
    let late = col(&format!("falls_last_{LATE_EPISODES}_episodes"));
    let policy = column_with(&header, "policy_mean_");
    let falls = column_with(&header, "policy_falls_of_");
    let mut runs = vec![];
    for (line, rec) in reader.records().enumerate() {
        let bad = || format!("{}, row {}", file.display(), line + 2);
        let rec = rec.with_context(bad)?;
        let get = |i: Option<usize>| -> Result<Option<&str>> {
            Ok(match i {
                None => None,
                Some(i) => Some(rec.get(i).with_context(bad)?).filter(|s| !s.is_empty()),
            })
        };
        let run: usize = parse(get(Some(0))?, "run")
            .with_context(bad)?
            .with_context(|| format!("{}: no run index", bad()))?;
        runs.push(RunRow {
            run,
            best_at: at
                .iter()
                .map(|&i| parse(get(i)?, "cost").with_context(bad))
                .collect::<Result<_>>()?,
            best_episode: parse(get(best_episode)?, "episode").with_context(bad)?,
            policy_mean: parse(get(policy.map(|p| p.0))?, "cost").with_context(bad)?,
            policy_falls: parse(get(falls.map(|p| p.0))?, "count").with_context(bad)?,
            late_falls: parse(get(late)?, "count").with_context(bad)?,
        });
    }
    let steps_file = file
        .to_str()
        .and_then(|s| s.strip_suffix("_runs.csv"))
        .map(|s| PathBuf::from(format!("{s}_best_so_far.csv")));
    let steps = match steps_file {
        Some(f) if f.is_file() => read_steps(&f)?,
        _ => vec![],
    };
    Ok(Study {
        label: input.label.clone(),
        source: file.display().to_string(),
        policy_rollouts: policy.and_then(|p| p.1).or(falls.and_then(|p| p.1)),
        runs,
        steps,
    })
}

/// A step function `run, episode, best_so_far` as [`write`] keeps it.
fn read_steps(file: &Path) -> Result<Vec<(usize, usize, f64)>> {
    let mut reader =
        csv::Reader::from_path(file).with_context(|| format!("cannot read {}", file.display()))?;
    let mut out = vec![];
    for (line, rec) in reader.records().enumerate() {
        let bad = || format!("{}, row {}", file.display(), line + 2);
        let rec = rec.with_context(bad)?;
        if rec.len() < 3 {
            bail!("{}: need run, episode, best_so_far", bad());
        }
        out.push((
            rec[0].parse().with_context(bad)?,
            rec[1].parse().with_context(bad)?,
            rec[2].parse().with_context(bad)?,
        ));
    }
    Ok(out)
}

/// Every training read and compared with the first.
pub fn compare(inputs: &[Input], budgets: &[usize]) -> Result<Comparison> {
    if inputs.is_empty() {
        bail!("nothing to compare: give one or more trainings");
    }
    if budgets.is_empty() || budgets.contains(&0) {
        bail!("the budgets must be one or more episode counts of at least 1");
    }
    for (i, a) in inputs.iter().enumerate() {
        if slug(&a.label).is_empty() {
            bail!(
                "the label `{}` has no letter or digit to name its files by",
                a.label
            );
        }
        if let Some(b) = inputs[..i]
            .iter()
            .find(|b| slug(&b.label) == slug(&a.label))
        {
            bail!(
                "two trainings would write the same files (`{}` and `{}`): give each its own LABEL=",
                b.label,
                a.label
            );
        }
    }
    let studies: Vec<Study> = inputs
        .iter()
        .map(|i| load(i, budgets))
        .collect::<Result<_>>()?;
    let measure = |name: String, value: &dyn Fn(&RunRow) -> Option<f64>| {
        let values: Vec<Vec<f64>> = studies
            .iter()
            .map(|s| s.runs.iter().filter_map(value).collect())
            .collect();
        Measure {
            name,
            stats: values.iter().map(|v| Stats::of(v)).collect(),
            tests: values[1..]
                .iter()
                .map(|v| Test::of(&values[0], v))
                .collect(),
        }
    };
    let mut measures: Vec<Measure> = budgets
        .iter()
        .enumerate()
        .map(|(i, b)| measure(format!("best so far at {b}"), &|r| r.best_at[i]))
        .collect();
    measures.push(measure("learned policy".into(), &|r| r.policy_mean));
    measures.push(measure("learned policy's falls".into(), &|r| {
        r.policy_falls.map(|f| f as f64)
    }));
    measures.push(measure(
        format!("episodes that fell, of the last {LATE_EPISODES}"),
        &|r| r.late_falls.map(|f| f as f64),
    ));
    Ok(Comparison {
        budgets: budgets.to_vec(),
        studies,
        measures,
    })
}

/// A cost in a table: four significant digits (none after the point from 1000), exponent
/// form from 1e5.
fn cost(x: f64) -> String {
    let a = x.abs();
    if a >= 1e5 {
        format!("{x:.2e}")
    } else if a == 0.0 || !a.is_finite() || x.fract() == 0.0 {
        format!("{x}")
    } else {
        let decimals = (3 - a.log10().floor() as i32).clamp(0, 6) as usize;
        format!("{x:.decimals$}")
    }
}

/// A Markdown table: a `measure` column, then one column per name.
fn table<'a>(
    names: impl Iterator<Item = &'a str>,
    rows: impl Iterator<Item = (String, Vec<String>)>,
) -> String {
    let names: Vec<&str> = names.collect();
    let mut out = format!(
        "| measure | {} |\n|---|{}\n",
        names.join(" | "),
        "---|".repeat(names.len())
    );
    for (name, cells) in rows {
        out += &format!("| {name} | {} |\n", cells.join(" | "));
    }
    out
}

/// The comparison as Markdown: one table of statistics, one of tests against the first.
pub fn markdown(c: &Comparison) -> String {
    let labels = || c.studies.iter().map(|s| s.label.as_str());
    let mut out = table(
        labels(),
        c.measures.iter().map(|m| {
            let cells = m.stats.iter().map(|s| match s {
                None => String::new(),
                Some(s) => format!(
                    "{} ± {} (median {}, {}-{}; {} runs)",
                    cost(s.mean),
                    cost(s.std),
                    cost(s.median),
                    cost(s.min),
                    cost(s.max),
                    s.n
                ),
            });
            (m.name.clone(), cells.collect())
        }),
    );
    if c.studies.len() > 1 {
        let first = &c.studies[0].label;
        out += &format!(
            "\nMann-Whitney, {first} against each other training (U: pairs of runs in which {first} is lower, ties half; two-sided p by the normal approximation):\n\n"
        );
        out += &table(
            labels().skip(1),
            c.measures.iter().map(|m| {
                let cells = m.tests.iter().map(|t| match t {
                    None => String::new(),
                    Some(t) => format!(
                        "U = {} of {}, z = {:.2}, p = {}",
                        t.first_lower,
                        t.pairs,
                        t.z,
                        p_value(t.p)
                    ),
                });
                (m.name.clone(), cells.collect())
            }),
        );
    }
    out += "\nRead from:\n";
    for s in &c.studies {
        out += &format!("- {}: {}\n", s.label, s.source);
    }
    out
}

/// A label as a file name: lower-case letters and digits, every other run of characters
/// one `_` ("PMP cap 10" → "pmp_cap_10").
pub fn slug(label: &str) -> String {
    let mut out = String::new();
    for c in label.chars() {
        if c.is_ascii_alphanumeric() {
            out.push(c.to_ascii_lowercase());
        } else if !out.is_empty() && !out.ends_with('_') {
            out.push('_');
        }
    }
    out.trim_end_matches('_').to_string()
}

/// Writes `compare.md`, `summary.json` (the comparison with how it was made), each training's `<label>_runs.csv` and
/// `<label>_best_so_far.csv` (the tables it can be read back from) and `best_so_far.png`
/// (the median over runs of the best cost so far, titled `title` or by its budget).
pub fn write(
    c: &Comparison,
    dir: &OutDir,
    title: Option<&str>,
    provenance: &super::Provenance,
) -> Result<()> {
    #[derive(Serialize)]
    struct Out<'a> {
        provenance: &'a super::Provenance,
        comparison: &'a Comparison,
    }
    dir.write_bytes("compare.md", markdown(c).as_bytes())?;
    dir.write_json(
        "summary.json",
        &Out {
            provenance,
            comparison: c,
        },
    )?;
    for s in &c.studies {
        let r = s.policy_rollouts.unwrap_or(100);
        let mut header: Vec<String> = vec!["run".into()];
        header.extend(c.budgets.iter().map(|b| format!("best_at_{b}")));
        header.extend([
            "best_episode".into(),
            format!("policy_mean_{r}_rollouts"),
            format!("policy_falls_of_{r}"),
            format!("falls_last_{LATE_EPISODES}_episodes"),
        ]);
        let header: Vec<&str> = header.iter().map(String::as_str).collect();
        let opt = |x: Option<f64>| x.map(num).unwrap_or_default();
        let count = |x: Option<usize>| x.map(|v| v.to_string()).unwrap_or_default();
        dir.write_csv(
            &format!("{}_runs.csv", slug(&s.label)),
            &header,
            s.runs.iter().map(|row| {
                let mut v = vec![row.run.to_string()];
                v.extend(row.best_at.iter().map(|&b| opt(b)));
                v.extend([
                    count(row.best_episode),
                    opt(row.policy_mean),
                    count(row.policy_falls),
                    count(row.late_falls),
                ]);
                v
            }),
        )?;
        if !s.steps.is_empty() {
            dir.write_csv(
                &format!("{}_best_so_far.csv", slug(&s.label)),
                &["run", "episode", "best_so_far"],
                s.steps
                    .iter()
                    .map(|&(r, e, b)| vec![r.to_string(), e.to_string(), num(b)]),
            )?;
        }
    }
    let last = *c.budgets.iter().max().unwrap_or(&1);
    let bands: Vec<_> = c
        .studies
        .iter()
        .filter(|s| !s.steps.is_empty())
        .map(|s| median_curve(s, last))
        .collect();
    if !bands.is_empty() {
        use crate::output::plot::{Axes, lines};
        dir.write_png("best_so_far.png", |p| {
            lines(
                p,
                &Axes::learning(title.map_or_else(
                    || format!("Best cost so far over {last} episodes"),
                    str::to_string,
                )),
                &bands,
                &[],
                &[],
            )
        })?;
    }
    Ok(())
}

/// The median over a training's runs of the best cost so far at episodes `1..=last`,
/// from its step function; where fewer than half the runs have a cost yet, none.
fn median_curve(s: &Study, last: usize) -> crate::output::plot::Band {
    let mut runs: Vec<usize> = s.steps.iter().map(|x| x.0).collect();
    runs.dedup();
    let mut per_run: Vec<Vec<f64>> = vec![vec![f64::INFINITY; last]; runs.len()];
    for (i, run) in runs.iter().enumerate() {
        for &(_, e, b) in s.steps.iter().filter(|x| x.0 == *run) {
            for v in per_run[i].iter_mut().skip(e.saturating_sub(1)) {
                *v = b;
            }
        }
    }
    let (x, y): (Vec<f64>, Vec<f64>) = (0..last)
        .filter_map(|e| {
            let col: Vec<f64> = per_run.iter().map(|r| r[e]).collect();
            median(&col)
                .filter(|m| m.is_finite())
                .map(|m| ((e + 1) as f64, m))
        })
        .unzip();
    crate::output::plot::Band {
        label: format!("{}: median of best so far, {} runs", s.label, runs.len()),
        x,
        y,
        spread: None,
        reference: false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    /// Two tables whose runs are ordered: the counts of the test are the pairs'.
    #[test]
    fn u_counts_the_pairs_in_which_the_first_is_lower() {
        let dir = std::env::temp_dir().join(format!("pmp-compare-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let a = table(
            &dir,
            "a_runs.csv",
            "run,best_at_10,policy_mean_100_rollouts,policy_falls_of_100\n0,1,5,0\n1,2,6,0\n2,3,,\n",
        );
        let b = table(&dir, "b_runs.csv", "run,best_at_10\n0,2.5\n1,4\n");
        let inputs = [
            Input {
                label: "A".into(),
                path: a,
            },
            Input {
                label: "B".into(),
                path: b,
            },
        ];
        let c = compare(&inputs, &[10, 20]).unwrap();
        let at10 = &c.measures[0];
        let t = at10.tests[0].as_ref().unwrap();
        // A's 1 and 2 are below both of B's, its 3 below only 4: 5 of 6 pairs.
        assert_eq!((t.first_lower, t.pairs), (5.0, 6));
        let s = at10.stats[0].as_ref().unwrap();
        assert_eq!(
            (s.n, s.mean, s.median, s.min, s.max),
            (3, 2.0, 2.0, 1.0, 3.0)
        );
        // A budget the tables do not hold, and B's missing policies: nothing, no error.
        assert!(c.measures[1].stats.iter().all(Option::is_none));
        assert!(c.measures[2].tests[0].is_none());
        assert_eq!(c.studies[0].policy_rollouts, Some(100));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_malformed_table_is_refused_with_its_row() {
        let dir = std::env::temp_dir().join(format!("pmp-compare-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let a = table(&dir, "a_runs.csv", "run,best_at_10\n0,1\n1,x\n");
        let e = compare(
            &[Input {
                label: "A".into(),
                path: a,
            }],
            &[10],
        )
        .unwrap_err();
        let text = format!("{e:#}");
        assert!(text.contains("row 3") && text.contains("`x`"), "{text}");
        let b = table(&dir, "b.csv", "episode,cost\n1,2\n");
        let e = compare(
            &[Input {
                label: "B".into(),
                path: b,
            }],
            &[10],
        )
        .unwrap_err();
        assert!(format!("{e:#}").contains("not a runs table"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
