//! The generic pipeline from the command line: every task with both primitives, task
//! defaults, flags that do not apply refused, and one rule for output folders.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn pmp_in(dir: &Path, args: &[&str]) -> Output {
    std::fs::create_dir_all(dir).unwrap();
    Command::new(env!("CARGO_BIN_EXE_pmp"))
        .current_dir(dir)
        .args(args)
        .output()
        .expect("pmp runs")
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pmp-pipeline-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// `pmp train --task balance --method dmp` with `alg`, `runs` runs of `episodes`
/// episodes on `threads` threads (into `out`, or the default folder).
fn train_dmp(
    dir: &Path,
    alg: &str,
    runs: &str,
    episodes: &str,
    threads: &str,
    out: Option<&str>,
) -> Output {
    let mut args = vec![
        "train",
        "--task",
        "balance",
        "--method",
        "dmp",
        "--algorithm",
        alg,
        "--runs",
        runs,
        "--episodes",
        episodes,
        "--threads",
        threads,
    ];
    if let Some(o) = out {
        args.extend(["--out", o]);
    }
    pmp_in(dir, &args)
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Each of these flags does not apply to the task, method or policy chosen: a one-line
/// error naming the flag, a non-zero exit, nothing written.
#[test]
fn flags_that_do_not_apply_are_refused_by_name() {
    let dir = scratch("flags");
    let cases: &[(&[&str], &str)] = &[
        (
            &["train", "--task", "via-point", "--force", "10"],
            "--force",
        ),
        (
            &["train", "--task", "via-point", "--ankle-range", "0.3"],
            "--ankle-range",
        ),
        (
            &["train", "--task", "via-point", "--fix-via-velocities"],
            "--fix-via-velocities",
        ),
        (
            &["train", "--task", "via-point", "--sine", "portable"],
            "--sine",
        ),
        (
            &["evaluate", "--task", "via-point", "--sine", "portable"],
            "--sine",
        ),
        (
            &["generalize", "--task", "via-point", "--sine", "portable"],
            "--sine",
        ),
        (&["train", "--method", "dmp", "--kappa", "0.1"], "--kappa"),
        (
            &[
                "train",
                "--task",
                "balance",
                "--method",
                "dmp",
                "--fix-via-velocities",
            ],
            "--fix-via-velocities",
        ),
        (&["train", "--algorithm", "pi2", "--method", "pmp"], "pi2"),
        (
            &["plan", "--task", "via-point", "--arm-start", "0.5"],
            "--arm-start",
        ),
        (&["plan", "--task", "via-point", "--force", "10"], "--force"),
        (&["plan", "--task", "balance", "--noise", "3"], "--noise"),
        (
            &["evaluate", "--task", "balance", "--kappa", "0.1"],
            "--kappa",
        ),
        (
            &[
                "generalize",
                "--task",
                "balance",
                "--target",
                "1",
                "--arm-start",
                "0",
            ],
            "--target",
        ),
        (
            &["generalize", "--task", "via-point", "--arm-target", "1"],
            "--arm-target",
        ),
    ];
    for (args, flag) in cases {
        let o = pmp_in(&dir, args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(err.contains(flag), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(!dir.join("results").exists(), "{args:?} wrote results");
    }
    // Config-only settings: the planner's sweep cap belongs to the balancing PMP.
    for (config, flag) in [
        (
            "task = \"via-point\"\nplanner_sweeps = 20\n",
            "planner_sweeps",
        ),
        (
            "task = \"balance\"\nmethod = \"dmp\"\nplanner_sweeps = 20\n",
            "planner_sweeps",
        ),
        ("task = \"balance\"\nplanner_sweeps = 0\n", "planner_sweeps"),
    ] {
        let file = dir.join("config.toml");
        std::fs::write(&file, config).unwrap();
        let o = pmp_in(&dir, &["train", "--config", file.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{config} succeeded");
        assert!(err.contains(flag), "{config}: {err}");
        assert!(!dir.join("results").exists(), "{config} wrote results");
    }
}

/// `pmp train --task balance` takes the balancing study's size (10 runs of 1000
/// episodes), not the via-point task's 15 of 2000; flags still override it.
#[test]
fn balance_training_uses_the_balance_defaults() {
    use pmp::experiments::TaskKind;
    use pmp::experiments::train::TrainSettings;
    let b = TrainSettings::for_task(TaskKind::Balance);
    assert_eq!((b.runs, b.episodes, b.rollouts()), (10, 1000, 10));
    let v = TrainSettings::for_task(TaskKind::ViaPoint);
    assert_eq!((v.runs, v.episodes, v.rollouts()), (15, 2000, 20));
    let dir = scratch("defaults");
    let o = pmp_in(
        &dir,
        &[
            "train",
            "--task",
            "balance",
            "--method",
            "dmp",
            "--episodes",
            "3",
            "--json",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(s["settings"]["runs"], 10);
    assert_eq!(s["runs"].as_array().unwrap().len(), 10);
    // Its folder follows the one rule: results/train-<task>-<method>-<algorithm>.
    assert!(
        dir.join("results/train-balance-dmp-cma/summary.json")
            .exists()
    );
}

/// `--sine portable` reaches the robot: the evaluation records it and its costs differ
/// from the default's in their last bits only; the default, libm, leaves the key unwritten.
#[test]
fn the_portable_sine_is_recorded_and_used() {
    let dir = scratch("sine");
    let policy = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/planner_b_upright.json");
    let run = |out: &str, extra: &[&str]| {
        let mut args = vec![
            "evaluate",
            "--task",
            "balance",
            "--policy",
            policy.to_str().unwrap(),
            "--rollouts",
            "2",
            "--json",
            "--out",
            out,
        ];
        args.extend_from_slice(extra);
        let o = pmp_in(&dir, &args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()
    };
    let (libm, portable) = (run("libm", &[]), run("portable", &["--sine", "portable"]));
    assert!(libm["settings"].get("sine").is_none());
    assert_eq!(portable["settings"]["sine"], "portable");
    let cost = |s: &serde_json::Value| s["cost_mean"].as_f64().unwrap();
    assert_eq!(portable["fallen"], 0);
    assert_ne!(cost(&libm), cost(&portable));
    assert!((cost(&libm) - cost(&portable)).abs() < 1e-9 * cost(&libm));
}

/// The DMP on the robot, end to end: trained by CMA-ES and by PI², evaluated and
/// generalised from its policy file; each result in its own folder, none in the PMP's.
#[test]
fn the_balance_dmp_trains_evaluates_and_generalises() {
    let dir = scratch("dmp");
    for alg in ["cma", "pi2"] {
        let o = train_dmp(&dir, alg, "2", "20", "2", None);
        assert!(
            o.status.success(),
            "{alg}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let s = json(&dir.join(format!("results/train-balance-dmp-{alg}/summary.json")));
        assert_eq!(s["method"], "dmp");
        assert_eq!(s["runs"][0]["params"].as_object().unwrap().len(), 48);
        // A learning curve of every episode, one scalar cost each.
        let curve = std::fs::read_to_string(dir.join(format!(
            "results/train-balance-dmp-{alg}/learning_curve.csv"
        )))
        .unwrap();
        assert_eq!(curve.lines().count(), 1 + 2 * 20);
    }
    let o = pmp_in(
        &dir,
        &[
            "evaluate",
            "--task",
            "balance",
            "--method",
            "dmp",
            "--rollouts",
            "3",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let e = json(&dir.join("results/evaluate-balance-dmp/summary.json"));
    assert_eq!(
        (e["method"].as_str(), e["rollouts"].as_u64()),
        (Some("dmp"), Some(3))
    );
    assert!(
        dir.join("results/evaluate-balance-dmp/joint_angles.png")
            .exists()
    );
    let o = pmp_in(
        &dir,
        &[
            "generalize",
            "--task",
            "balance",
            "--method",
            "dmp",
            "--arm-target",
            "1",
            "-0.2",
            "--rollouts",
            "2",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let g = json(&dir.join("results/generalize-balance-dmp/summary.json"));
    assert_eq!(g["method"], "dmp");
    assert_eq!(g["settings"].as_array().unwrap().len(), 2);
    assert!(!dir.join("results/evaluate-balance-pmp").exists());
    assert!(!dir.join("results/generalize-balance-pmp").exists());
}

/// The baselines write under their own names, never into the learned PMP's folder.
#[test]
fn a_baseline_never_writes_into_the_pmp_folder() {
    let dir = scratch("baseline");
    for b in ["linear", "extrinsic"] {
        let o = pmp_in(
            &dir,
            &[
                "evaluate",
                "--task",
                "balance",
                "--policy",
                b,
                "--rollouts",
                "2",
            ],
        );
        assert!(
            o.status.success(),
            "{b}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(
            dir.join(format!("results/evaluate-balance-{b}/summary.json"))
                .exists()
        );
    }
    assert!(!dir.join("results/evaluate-balance-pmp").exists());
}

/// `plan` and `simulate` take `--config` like every command, and draw the robot's
/// trajectories.
#[test]
fn plan_and_simulate_take_a_config_and_draw() {
    let dir = scratch("config");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("sim.toml"),
        "task = \"balance\"\nforce = 10.0\narm_start = 0.2\nout = \"sim\"\n",
    )
    .unwrap();
    let o = pmp_in(&dir, &["simulate", "--config", "sim.toml", "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(dir.join("sim/trajectory.png").exists());
    std::fs::write(
        dir.join("plan.toml"),
        "task = \"via-point\"\nnoise = 0.0\nout = \"p\"\n",
    )
    .unwrap();
    let o = pmp_in(&dir, &["plan", "--config", "plan.toml"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(dir.join("p/controller.csv").exists());
    std::fs::write(dir.join("bad.toml"), "task = \"via-point\"\nforce = 1.0\n").unwrap();
    let o = pmp_in(&dir, &["plan", "--config", "bad.toml"]);
    assert!(!o.status.success());
    // The error names the key where it was given: in the config, not as a flag.
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("`force` in bad.toml"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// A balancing DMP training gives the same bytes for any number of threads (every run has
/// its own random streams), with PI² as with CMA-ES.
#[test]
fn balance_dmp_results_do_not_depend_on_the_thread_count() {
    let dir = scratch("threads");
    for alg in ["cma", "pi2"] {
        let curves: Vec<String> = ["1", "2"]
            .iter()
            .map(|t| {
                let out = format!("t{t}-{alg}");
                let o = train_dmp(&dir, alg, "3", "12", t, Some(&out));
                assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
                std::fs::read_to_string(dir.join(&out).join("learning_curve.csv")).unwrap()
            })
            .collect();
        assert_eq!(curves[0], curves[1], "{alg}");
    }
}

/// `pmp compare` reads a training's folder and the runs table it writes alike: each run's
/// best so far at the last episode is the run's best cost, a training against itself ties
/// (U is half the pairs, p = 1), and the tables read back give the same comparison.
#[test]
fn compare_reads_trainings_and_its_own_tables_alike() {
    let dir = scratch("compare");
    let o = train_dmp(&dir, "cma", "3", "20", "2", Some("a"));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let compare = |args: &[&str]| -> serde_json::Value {
        let mut all = vec!["compare", "--budgets", "10,20", "--json"];
        all.extend(args);
        let o = pmp_in(&dir, &all);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let c = compare(&["A=a", "B=a", "--out", "c"]);
    let s = json(&dir.join("a/summary.json"));
    for r in 0..3 {
        assert_eq!(
            c["studies"][0]["runs"][r]["best_at"][1],
            s["runs"][r]["best_cost"]
        );
    }
    let at20 = &c["measures"][1]["tests"][0];
    assert_eq!(
        (at20["first_lower"].as_f64(), at20["pairs"].as_u64()),
        (Some(4.5), Some(9))
    );
    // z = 0; the normal tail is accurate to about 1e-7.
    assert_eq!(at20["z"].as_f64(), Some(0.0));
    assert!((at20["p"].as_f64().unwrap() - 1.0).abs() < 1e-6);
    let back = compare(&["A=c/a_runs.csv", "B=c/b_runs.csv", "--out", "d"]);
    assert_eq!(back["measures"], c["measures"]);
    assert!(dir.join("c/best_so_far.png").is_file() && dir.join("d/best_so_far.png").is_file());
    // Falls are the robot's: a via-point training's costs of about 1000 are none.
    let o = pmp_in(
        &dir,
        &[
            "train",
            "--task",
            "via-point",
            "--runs",
            "2",
            "--episodes",
            "150",
            "--out",
            "v",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v = compare(&["v", "--out", "f"]);
    let row = &v["studies"][0]["runs"][0];
    assert!(row["late_falls"].is_null() && row["policy_mean"].is_null());
    assert!(row["best_at"][1].as_f64().unwrap() > 0.0);
    // Not a training: named, non-zero exit, nothing written.
    let o = pmp_in(&dir, &["compare", "c/compare.md", "--out", "e"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("not a runs table"));
    assert!(!dir.join("e").exists());
}
