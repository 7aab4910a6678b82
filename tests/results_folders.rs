//! Results folders a researcher can cite: whole or not at all, one run's files only,
//! resumable after an interrupt, refused when two runs would mix.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;

fn pmp_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pmp"))
        .current_dir(dir)
        .args(args)
        .output()
        .expect("pmp runs")
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pmp-folders-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Every file under `root`, relative, sorted.
fn files(root: &Path) -> Vec<String> {
    fn walk(d: &Path, root: &Path, out: &mut Vec<String>) {
        for e in std::fs::read_dir(d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, root, out);
            } else {
                out.push(p.strip_prefix(root).unwrap().to_string_lossy().to_string());
            }
        }
    }
    let mut v = vec![];
    walk(root, root, &mut v);
    v.sort();
    v
}

/// The names in `dir` that pmp uses for work in progress.
fn leftovers(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.starts_with(".pmp-") || n.ends_with(".partial"))
        .collect()
}

fn ok(o: &Output) {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// A rerun replaces the folder: a 2-run rerun after a 5-run run leaves no policy of the
/// old runs, and nothing but the finished folder is left beside it.
#[test]
fn a_rerun_replaces_the_whole_folder() {
    let dir = scratch("rerun");
    let train = |runs: &str, seed: &str| {
        pmp_in(
            &dir,
            &[
                "train",
                "--runs",
                runs,
                "--episodes",
                "50",
                "--seed",
                seed,
                "--out",
                "r",
            ],
        )
    };
    ok(&train("5", "1"));
    assert!(dir.join("r/policies/run_04.json").exists());
    ok(&train("2", "2"));
    let policies = files(&dir.join("r/policies"));
    assert_eq!(policies, ["run_00.json", "run_01.json"]);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("r/summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["settings"]["seed"], 2);
    assert!(leftovers(&dir).is_empty(), "{:?}", leftovers(&dir));

    // Generalising twice into one folder keeps only the second's files.
    let policy = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/planner_b_upright.json");
    let g = |flag: &str, v: &str| {
        pmp_in(
            &dir,
            &[
                "generalize",
                "--task",
                "balance",
                "--policy",
                policy.to_str().unwrap(),
                "--rollouts",
                "2",
                flag,
                v,
                "--out",
                "g",
            ],
        )
    };
    ok(&g("--arm-target", "2.0"));
    let first = files(&dir.join("g"));
    ok(&g("--arm-start", "0.2"));
    let second = files(&dir.join("g"));
    assert!(first.iter().any(|f| f.contains("arm_target")), "{first:?}");
    assert!(
        !second.iter().any(|f| f.contains("arm_target")),
        "the first run's files survived: {second:?}"
    );
    assert!(leftovers(&dir).is_empty(), "{:?}", leftovers(&dir));
}

/// An output path that cannot be a results folder is refused before any work, and a
/// folder of someone else's files is never replaced.
#[test]
fn unusable_output_folders_are_refused_up_front() {
    let dir = scratch("target");
    std::fs::write(dir.join("file"), "x").unwrap();
    std::fs::create_dir_all(dir.join("mine")).unwrap();
    std::fs::write(dir.join("mine/notes.txt"), "keep me").unwrap();
    for (out, needle) in [
        ("file", "is not a folder"),
        ("mine", "not a pmp result"),
        (".", "must name a folder"),
    ] {
        let started = std::time::Instant::now();
        let o = pmp_in(
            &dir,
            &["train", "--task", "balance", "--runs", "2", "--out", out],
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{out}");
        assert!(err.contains(needle), "{out}: {err}");
        // Refused before the balance training (minutes) started.
        assert!(
            started.elapsed().as_secs() < 30,
            "{out}: refused only after the work"
        );
    }
    assert_eq!(
        std::fs::read_to_string(dir.join("mine/notes.txt")).unwrap(),
        "keep me"
    );
    assert!(leftovers(&dir).is_empty(), "{:?}", leftovers(&dir));
}

/// A training interrupted by Ctrl-C keeps its finished runs; the same command resumes
/// them and writes the same bytes as a training never interrupted.
#[cfg(unix)]
#[test]
fn an_interrupted_training_resumes_to_the_same_bytes() {
    let dir = scratch("resume");
    let args = |out: &str| -> Vec<String> {
        [
            "train",
            "--task",
            "balance",
            "--method",
            "dmp",
            "--runs",
            "4",
            "--episodes",
            "150",
            "--threads",
            "1",
            "--out",
            out,
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    };
    ok(&pmp_in(
        &dir,
        &args("whole").iter().map(String::as_str).collect::<Vec<_>>(),
    ));

    let mut child = Command::new(env!("CARGO_BIN_EXE_pmp"))
        .current_dir(&dir)
        .args(args("cut"))
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Interrupt once the first run is kept.
    let kept = dir.join("cut.partial/run_0000.json");
    let waited = std::time::Instant::now();
    while !kept.exists() {
        assert!(waited.elapsed().as_secs() < 120, "no run was kept");
        assert!(
            child.try_wait().unwrap().is_none(),
            "finished before the interrupt"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(130));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cut.partial"), "{err}");
    assert!(
        !dir.join("cut").exists(),
        "an interrupted run wrote its folder"
    );
    assert!(
        !leftovers(&dir).iter().any(|n| n.starts_with(".pmp-")),
        "{:?}",
        leftovers(&dir)
    );

    // Other settings may not resume it.
    let mut other = args("cut");
    other.extend(["--seed".into(), "7".into()]);
    let o = pmp_in(&dir, &other.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("seed"));

    let o = pmp_in(
        &dir,
        &args("cut").iter().map(String::as_str).collect::<Vec<_>>(),
    );
    ok(&o);
    assert!(String::from_utf8_lossy(&o.stderr).contains("resuming"));
    assert!(!dir.join("cut.partial").exists());
    let (a, b) = (dir.join("whole"), dir.join("cut"));
    assert_eq!(files(&a), files(&b));
    for f in files(&a) {
        let (x, y) = (
            std::fs::read(a.join(&f)).unwrap(),
            std::fs::read(b.join(&f)).unwrap(),
        );
        if f == "summary.json" {
            // Only the output folder's own name differs.
            let s = String::from_utf8(x)
                .unwrap()
                .replace("\"whole\"", "\"cut\"");
            assert_eq!(s.as_bytes(), y.as_slice(), "{f}");
        } else {
            assert!(x == y, "{f} differs");
        }
    }
}

/// Two trainings into one folder at once: the second is refused, naming the first.
#[test]
fn a_second_training_into_the_same_folder_is_refused() {
    let dir = scratch("concurrent");
    let settings =
        pmp::experiments::train::TrainSettings::for_task(pmp::experiments::TaskKind::ViaPoint);
    // This process holds the folder as a training would.
    let store = pmp::experiments::checkpoint::RunStore::open(&dir.join("r"), &settings).unwrap();
    let o = pmp_in(
        &dir,
        &["train", "--runs", "2", "--episodes", "20", "--out", "r"],
    );
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("another pmp training"), "{err}");
    assert!(!dir.join("r").exists());
    store.finish().unwrap();
    ok(&pmp_in(
        &dir,
        &["train", "--runs", "2", "--episodes", "20", "--out", "r"],
    ));
}

/// A config's paths are relative to the config's folder, not the working directory.
#[test]
fn config_paths_are_relative_to_the_config() {
    let dir = scratch("relative");
    std::fs::create_dir_all(dir.join("conf")).unwrap();
    std::fs::create_dir_all(dir.join("elsewhere")).unwrap();
    std::fs::write(
        dir.join("conf/t.toml"),
        "runs = 2\nepisodes = 20\nout = \"../res/t\"\n",
    )
    .unwrap();
    ok(&pmp_in(
        &dir.join("elsewhere"),
        &["train", "--config", "../conf/t.toml"],
    ));
    assert!(dir.join("res/t/summary.json").exists());
    assert!(!dir.join("elsewhere/res").exists());
}

/// `pmp reproduce` reads every config before it runs any: a bad key in a late one
/// leaves no folder of the early ones.
#[test]
fn reproduce_checks_every_config_first() {
    let dir = scratch("reproduce");
    let exp = dir.join("experiments");
    std::fs::create_dir_all(&exp).unwrap();
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments");
    for e in std::fs::read_dir(&src).unwrap().flatten() {
        std::fs::copy(e.path(), exp.join(e.file_name())).unwrap();
    }
    let last = exp.join("fig5_dmp_target.toml");
    let mut text = std::fs::read_to_string(&last).unwrap();
    text.push_str("rolouts = 3\n");
    std::fs::write(&last, text).unwrap();
    let o = pmp_in(
        &dir,
        &[
            "reproduce",
            "--quick",
            "--experiments",
            "experiments",
            "--out",
            "results",
        ],
    );
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("fig5_dmp_target.toml") && err.contains("rolouts"),
        "{err}"
    );
    let written: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(written.len(), 1, "{written:?}");
}

/// `pmp reproduce --task balance --figure figure9` trains only what Figures 9 and 13 draw,
/// into the folders the whole study uses; run again with `--reuse` it draws the same
/// figure and rows from them without training again.
#[test]
fn a_figure_alone_makes_only_its_trainings_and_reuses_them() {
    let dir = scratch("figure");
    let exp = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments");
    let exp = exp.to_str().unwrap();
    let wrong = pmp_in(
        &dir,
        &["reproduce", "--figure", "figure9", "--out", "results"],
    );
    assert!(!wrong.status.success());
    let err = String::from_utf8_lossy(&wrong.stderr);
    assert!(err.contains("--task balance"), "{err}");
    assert!(!dir.join("results").exists());

    let args = [
        "reproduce",
        "--task",
        "balance",
        "--quick",
        "--figure",
        "figure9",
        "--experiments",
        exp,
        "--out",
        "results",
    ];
    let first = pmp_in(&dir, &args);
    ok(&first);
    // A fresh study resumes nothing: its trainings publish the runs its pool just made.
    let err = String::from_utf8_lossy(&first.stderr);
    assert!(!err.contains("resuming"), "{err}");
    let res = dir.join("results");
    let mut made: Vec<String> = std::fs::read_dir(&res)
        .unwrap()
        .flatten()
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().to_string())
        .collect();
    made.sort();
    assert_eq!(
        made,
        [
            "train-balance-dmp-cma",
            "train-balance-dmp-cma-negative-push",
            "train-balance-dmp-pi2",
            "train-balance-dmp-pi2-negative-push",
            "train-balance-pmp-cma",
            "train-balance-pmp-cma-fixed-via-velocities",
            "train-balance-pmp-cma-kappa",
            "train-balance-pmp-cma-negative-push",
        ]
    );
    let stamp = |d: &str| {
        let f = res.join(d).join("summary.json");
        (
            std::fs::metadata(&f).unwrap().modified().unwrap(),
            std::fs::read(&f).unwrap(),
        )
    };
    let before: Vec<_> = made.iter().map(|d| stamp(d)).collect();
    let png = std::fs::read(res.join("figure9.png")).unwrap();
    let report = std::fs::read_to_string(res.join("REPORT-figure9.md")).unwrap();
    // One row for each of the three methods at each push, two comparisons, two variants.
    assert_eq!(
        report.lines().filter(|l| l.starts_with("| ")).count(),
        1 + 10
    );

    // The eight trainings ran on one pool of threads: each is the training run alone
    // (its config at the quick sizes), to the byte: a CMA-ES and a PI² one here.
    for (config, folder) in [
        (
            "balance_train_negative_push",
            "train-balance-pmp-cma-negative-push",
        ),
        ("balance_train_dmp_pi2", "train-balance-dmp-pi2"),
    ] {
        let text = std::fs::read_to_string(Path::new(exp).join(format!("{config}.toml"))).unwrap();
        let kept: Vec<&str> = text
            .lines()
            .filter(|l| {
                !["runs", "episodes", "out"]
                    .iter()
                    .any(|k| l.starts_with(&format!("{k} =")))
            })
            .collect();
        let quick = format!(
            "runs = 2\nepisodes = 30\n{}\n[selection]\nrollouts = 20\n",
            kept.join("\n")
        );
        let file = dir.join(format!("{config}.toml"));
        std::fs::write(&file, quick).unwrap();
        // In a folder of its own with the same relative `--out`, which its summary names.
        let alone = dir.join("alone");
        std::fs::create_dir_all(&alone).unwrap();
        let out = format!("results/{folder}");
        ok(&pmp_in(
            &alone,
            &["train", "--config", file.to_str().unwrap(), "--out", &out],
        ));
        common::same_tree(&res.join(folder), &alone.join(&out));
    }

    let mut again = args.to_vec();
    again.push("--reuse");
    ok(&pmp_in(&dir, &again));
    let after: Vec<_> = made.iter().map(|d| stamp(d)).collect();
    assert!(before == after, "--reuse trained again");
    assert_eq!(std::fs::read(res.join("figure9.png")).unwrap(), png);
    assert_eq!(
        std::fs::read_to_string(res.join("REPORT-figure9.md")).unwrap(),
        report
    );
}
