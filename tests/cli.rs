//! The `pmp` command end to end: outputs, reproducibility, and clear errors on bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn pmp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pmp"))
        .args(args)
        .output()
        .expect("pmp runs")
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pmp-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn evaluate_optimal_reproduces_the_spec_figures() {
    let out = scratch("eval0");
    let o = pmp(&[
        "evaluate",
        "--policy",
        "optimal",
        "--noise",
        "0",
        "--rollouts",
        "5",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let c = s["cost_mean"].as_f64().unwrap();
    assert!((c - 640.9).abs() < 0.5, "noise-free cost {c}");
    for f in [
        "rollouts.csv",
        "costs.csv",
        "trajectories.png",
        "variance.png",
        "summary.json",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let out = scratch("eval20");
    let o = pmp(&[
        "evaluate",
        "--noise",
        "20",
        "--rollouts",
        "1000",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let s = json(&out.join("summary.json"));
    let c = s["cost_mean"].as_f64().unwrap();
    assert!((1120.0..=1210.0).contains(&c), "sigma = 20 cost {c}");
    assert_eq!(s["rollouts"].as_u64(), Some(1000));
}

#[test]
fn plan_writes_the_controller_for_every_control_step() {
    let out = scratch("plan");
    let o = pmp(&[
        "plan",
        "--task",
        "via-point",
        "--policy",
        "optimal",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let text = std::fs::read_to_string(out.join("controller.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t,O_0_0,O_0_1,o_0"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 49);
    // The file is the planner's controller, written without loss.
    use pmp::planner::AicoSettings;
    use pmp::primitives::ViaPointPmp;
    use pmp::tasks::ViaPointTask;
    let plan = ViaPointPmp::handset_optimal()
        .plan(&ViaPointTask::default(), 0.0, &AicoSettings::default())
        .unwrap();
    for (k, r) in rows.iter().enumerate() {
        assert_eq!(r[0] as usize, k + 1);
        assert_eq!(r[1], plan.controller.gains[k][(0, 0)]);
        assert_eq!(r[2], plan.controller.gains[k][(0, 1)]);
        assert_eq!(r[3], plan.controller.offsets[k][0]);
    }
    assert!(out.join("trajectory.csv").exists());
}

#[test]
fn train_is_the_same_whatever_the_number_of_threads() {
    let (a, b) = (scratch("thr1"), scratch("thr2"));
    for (dir, threads) in [(&a, "1"), (&b, "2")] {
        let o = pmp(&[
            "train",
            "--noise",
            "20",
            "--runs",
            "3",
            "--episodes",
            "150",
            "--seed",
            "9",
            "--threads",
            threads,
            "--out",
            dir.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let ca = std::fs::read(a.join("learning_curve.csv")).unwrap();
    assert_eq!(ca, std::fs::read(b.join("learning_curve.csv")).unwrap());
    assert_eq!(String::from_utf8_lossy(&ca).lines().count(), 1 + 3 * 150);
    // The summary points at policy files that evaluate accepts.
    let s = json(&a.join("summary.json"));
    assert_eq!(s["runs"].as_array().unwrap().len(), 3);
    for key in ["final_cost_mean", "final_cost_std"] {
        assert!(s[key].as_f64().is_some(), "{key}");
    }
    let file = a.join(s["runs"][0]["params_file"].as_str().unwrap());
    let e = scratch("thr-eval");
    let o = pmp(&[
        "evaluate",
        "--policy",
        file.to_str().unwrap(),
        "--rollouts",
        "3",
        "--out",
        e.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "learning_curve_summary.csv",
        "table1.csv",
        "learning_curve.png",
        "best_policy.json",
    ] {
        assert!(a.join(f).exists(), "{f} missing");
    }
}

/// Runs a bad command; it must fail with one line naming `needle`, no panic, no output.
fn refuses(args: &[&str], needle: &str) {
    let out = scratch(&format!(
        "bad-{}",
        needle.replace(|c: char| !c.is_alphanumeric(), "")
    ));
    let mut all: Vec<&str> = args.to_vec();
    let o_str = out.to_str().unwrap().to_string();
    all.extend(["--out", o_str.as_str()]);
    let o = pmp(&all);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{args:?} succeeded");
    assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    assert_eq!(
        err.trim_end().lines().count(),
        1,
        "{args:?}: not one line: {err}"
    );
    assert!(
        err.contains(needle),
        "{args:?}: '{err}' does not name '{needle}'"
    );
    assert!(!out.exists(), "{args:?} wrote {}", out.display());
    let name = out.file_name().unwrap().to_string_lossy().to_string();
    let left: Vec<String> = std::fs::read_dir(out.parent().unwrap())
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.starts_with(".pmp-") && n.ends_with(&name))
        .collect();
    assert!(left.is_empty(), "{args:?} left {left:?}");
}

/// [`refuses`] for a training config of the given text, written into `dir` as `name`.
fn refuses_config(dir: &std::path::Path, name: &str, text: &str, needle: &str) {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    refuses(&["train", "--config", path.to_str().unwrap()], needle);
}

#[test]
fn bad_input_gets_a_one_line_error_and_writes_nothing() {
    let dir = scratch("inputs");
    std::fs::create_dir_all(&dir).unwrap();
    let malformed = dir.join("malformed.json");
    std::fs::write(&malformed, "{ not json").unwrap();
    let other_task = dir.join("other.json");
    let out_of_range = dir.join("range.json");
    let base = pmp::experiments::policy::PolicyFile::handset_via_point_pmp();
    let mut t = base.clone();
    t.task = pmp::experiments::TaskKind::Balance;
    std::fs::write(&other_task, serde_json::to_string(&t).unwrap()).unwrap();
    let mut r = base.clone();
    r.params.insert("d1".into(), 0.9);
    std::fs::write(&out_of_range, serde_json::to_string(&r).unwrap()).unwrap();
    let bad_config = dir.join("bad.toml");
    std::fs::write(&bad_config, "runs = 3\nepisods = 10\n").unwrap();

    refuses(&["train", "--task", "walking"], "walking");
    refuses(&["train", "--method", "ilqr"], "ilqr");
    refuses(&["train", "--runs", "-3"], "--runs");
    refuses(&["train", "--episodes", "many"], "--episodes");
    refuses(&["train", "--runs", "0"], "--runs");
    refuses(&["train", "--noise", "-1"], "--noise");
    refuses(
        &["train", "--task", "balance", "--planner-sweeps", "0"],
        "--planner-sweeps",
    );
    refuses(
        &[
            "train",
            "--task",
            "balance",
            "--planner-sweeps",
            "99999999999999999999999",
        ],
        "--planner-sweeps",
    );
    refuses(&["train", "--planner-sweeps", "5"], "--planner-sweeps");
    refuses(
        &[
            "train",
            "--task",
            "balance",
            "--method",
            "dmp",
            "--planner-sweeps",
            "5",
        ],
        "--planner-sweeps",
    );
    refuses(
        &["train", "--config", bad_config.to_str().unwrap()],
        "episods",
    );
    // Settings of one search or one task given to another are refused, not ignored.
    refuses_config(
        &dir,
        "cma_pi2.toml",
        "method = \"dmp\"\nalgorithm = \"pi2\"\n[cma]\nsurrogate = true\n",
        "[cma]",
    );
    refuses_config(
        &dir,
        "warm.toml",
        "task = \"via-point\"\nwarm_start = true\n",
        "warm_start",
    );
    refuses(
        &["evaluate", "--policy", "/no/such/policy.json"],
        "/no/such/policy.json",
    );
    refuses(
        &["evaluate", "--policy", malformed.to_str().unwrap()],
        "malformed",
    );
    refuses(
        &["evaluate", "--policy", other_task.to_str().unwrap()],
        "balance",
    );
    refuses(
        &["evaluate", "--policy", out_of_range.to_str().unwrap()],
        "d1",
    );
    refuses(&["plan", "--policy", out_of_range.to_str().unwrap()], "d1");
    refuses(&["evaluate", "--rollouts", "0"], "--rollouts");

    // Counts and magnitudes without bounds once panicked, aborted or ran forever.
    let huge = "18446744073709551615";
    refuses(&["train", "--runs", huge], "--runs");
    refuses(&["train", "--runs", "1000000000"], "--runs");
    refuses(
        &["train", "--rollouts-per-eval", huge],
        "--rollouts-per-eval",
    );
    refuses(
        &["train", "--runs", "10000", "--episodes", "1000000"],
        "--runs x --episodes",
    );
    refuses(&["evaluate", "--rollouts", "100000000000"], "--rollouts");
    refuses(
        &["evaluate", "--task", "balance", "--rollouts", huge],
        "--rollouts",
    );
    refuses(&["train", "--noise", "1e308"], "1e308");
    refuses(&["train", "--noise", "-inf"], "--noise");
    refuses(&["train", "--noise", "nan"], "--noise");
    refuses(&["plan", "--task", "balance", "--kappa", "-1"], "--kappa");
    refuses(&["plan", "--coarse", "2"], "--coarse is a balance setting");
    refuses(
        &["plan", "--task", "balance", "--coarse", "0"],
        "--coarse must",
    );
    refuses(
        &[
            "plan",
            "--task",
            "balance",
            "--keep-linearisations",
            "-1e-6",
        ],
        "--keep-linearisations must",
    );
    refuses(
        &["plan", "--short-first", "1.2"],
        "--short-first is a balance setting",
    );
    let b = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/experiments/planner_b_upright.json"
    );
    for bad in ["0", "0.004", "-1", "4.99", "nan"] {
        refuses(
            &[
                "plan",
                "--task",
                "balance",
                "--policy",
                b,
                "--short-first",
                bad,
            ],
            "--short-first must be a time in [0.01, 4.99) s",
        );
    }
    refuses(&["evaluate", "--policy", "/dev/zero"], "/dev/zero");
    refuses(&["train", "--config", "/dev/zero"], "/dev/zero");
    refuses(&["simulate", "--controls", "/dev/zero"], "/dev/zero");
    refuses_config(
        &dir,
        "stiff.toml",
        "task = \"balance\"\njoint_limit_stiffness = -1e300\n",
        "joint_limit_stiffness must be",
    );
    refuses_config(&dir, "noisy.toml", "noise = -5.0\n", "`noise` in");
    refuses_config(&dir, "empty_out.toml", "out = \"\"\n", "`out`");
    // The balance task's own settings on the via-point task, a DMP asked to re-plan.
    refuses(&["evaluate", "--replan-every", "5"], "--replan-every");
    refuses(
        &["generalize", "--with", "x.json", "--target", "0.5"],
        "--with",
    );
    refuses(&["train", "--phases", "3"], "--phases");
    refuses(&["train", "--task", "balance", "--phases", "0"], "--phases");
    refuses(
        &[
            "evaluate",
            "--task",
            "balance",
            "--method",
            "dmp",
            "--replan-every",
            "5",
        ],
        "re-plans a PMP",
    );
}

#[test]
fn generalize_pmp_keeps_the_via_point_and_dmp_does_not() {
    let read = |method: &str, flag: &str, values: &[&str]| {
        let out = scratch(&format!("gen-{method}-{flag}"));
        let mut args = vec![
            "generalize",
            "--task",
            "via-point",
            "--method",
            method,
            "--policy",
            "optimal",
            flag,
        ];
        args.extend_from_slice(values);
        args.extend(["--out", out.to_str().unwrap(), "--json"]);
        let o = pmp(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        for f in [
            "generalize.csv",
            "mean_trajectories.csv",
            "generalize.png",
            "summary.json",
        ] {
            assert!(out.join(f).exists(), "{f}");
        }
        let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        s["settings"].as_array().unwrap().clone()
    };
    let starts = ["-0.6", "-0.4", "-0.2", "0", "0.2", "0.4", "0.6"];
    let targets = ["1.5", "1.25", "1", "0.75", "0.5"];
    for (flag, values) in [("--start", &starts[..]), ("--target", &targets[..])] {
        let p = read("pmp", flag, values);
        let d = read("dmp", flag, values);
        assert_eq!(p.len(), values.len());
        for (sp, sd) in p.iter().zip(&d) {
            let (ep, ed) = (
                sp["via_point_error"].as_f64().unwrap(),
                sd["via_point_error"].as_f64().unwrap(),
            );
            assert!(ep < 0.02, "PMP misses the via-point by {ep} at {sp}");
            let moved =
                sp["start"].as_f64().unwrap() != 0.0 || sp["target"].as_f64().unwrap() != 1.0;
            if moved {
                assert!(ed > 2.0 * ep && ed > 0.03, "DMP error {ed} at {sd}");
            }
            assert!(sp["cost"].as_f64().unwrap().is_finite());
        }
    }
}

#[test]
fn dmp_bad_input_is_refused() {
    let dir = scratch("dmp-inputs");
    std::fs::create_dir_all(&dir).unwrap();
    let dmp_file = dir.join("dmp.json");
    let space = pmp::experiments::policy_space(
        pmp::experiments::TaskKind::ViaPoint,
        pmp::experiments::MethodKind::Dmp,
    );
    let f = pmp::experiments::policy::PolicyFile::new(
        pmp::experiments::TaskKind::ViaPoint,
        pmp::experiments::MethodKind::Dmp,
        &space,
        &space.centre(),
        0.0,
        None,
        pmp::experiments::Provenance::new("test", 0),
    );
    std::fs::write(&dmp_file, serde_json::to_string(&f).unwrap()).unwrap();
    refuses(
        &[
            "evaluate",
            "--method",
            "pmp",
            "--policy",
            dmp_file.to_str().unwrap(),
        ],
        "dmp",
    );
    refuses(
        &["generalize", "--method", "pmp", "--target", "3.5"],
        "target",
    );
    refuses(
        &["generalize", "--method", "dmp", "--start", "-2.5"],
        "start",
    );
    refuses(&["generalize", "--method", "dmp"], "--target");
    refuses(&["train", "--method", "pmp", "--algorithm", "pi2"], "pi2");
}

#[test]
fn the_planner_sweeps_flag_is_the_configs_setting() {
    // `--planner-sweeps N` learns as a config with `planner_sweeps = N` does, and a cap
    // other than the default's changes the plans, so the flag is not ignored.
    let dir = scratch("sweeps");
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("sweeps.toml");
    std::fs::write(
        &config,
        "task = \"balance\"\nruns = 1\nepisodes = 4\nplanner_sweeps = 2\n",
    )
    .unwrap();
    let curve = |args: &[&str], name: &str| {
        let out = dir.join(name);
        let mut all = args.to_vec();
        all.extend(["--out", out.to_str().unwrap()]);
        let o = pmp(&all);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        std::fs::read_to_string(out.join("learning_curve.csv")).unwrap()
    };
    let short = [
        "train",
        "--task",
        "balance",
        "--runs",
        "1",
        "--episodes",
        "4",
    ];
    let by_flag = curve(&[&short[..], &["--planner-sweeps", "2"]].concat(), "flag");
    let by_config = curve(&["train", "--config", config.to_str().unwrap()], "config");
    let by_default = curve(&short, "default");
    assert_eq!(by_flag, by_config);
    assert_ne!(by_flag, by_default);
}

/// `pmp plan` says in one line what the plan came to: a plan that stops short of the
/// stopping rule, or whose controller lets the robot fall, is named so, not only written.
#[test]
fn plan_says_whether_it_converged_and_whether_the_robot_stands() {
    let policy = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/experiments/planner_b_upright.json"
    );
    let line = |extra: &[&str], name: &str| {
        let out = scratch(name);
        let mut args = vec!["plan", "--task", "balance", "--policy", policy];
        args.extend_from_slice(extra);
        args.extend(["--out", out.to_str().unwrap()]);
        let o = pmp(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let s: serde_json::Value = json(&out.join("summary.json"));
        let _ = std::fs::remove_dir_all(&out);
        (String::from_utf8_lossy(&o.stderr).to_string(), s)
    };
    let (ok, s) = line(&[], "headline-b");
    assert_eq!(s["converged"], true);
    assert!(
        ok.contains("converged;") && ok.contains("keeps balance"),
        "{ok}"
    );
    // A push the torques cannot recover from: the plan runs to its caps and falls.
    let (bad, s) = line(&["--force", "1000"], "headline-push");
    assert_eq!(s["converged"], false);
    assert_eq!(s["noise_free_rollout"]["fallen"], true);
    assert!(
        bad.contains("NOT converged") && bad.contains("FALLS"),
        "{bad}"
    );
}
