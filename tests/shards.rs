//! A study split into shards and merged (issue 13), here without SLURM: the merge gives
//! the bytes of the unsplit run; a missing shard, shards of two settings or of two splits
//! are refused before anything is written; a shard that failed is run again alone and the
//! merge then completes. `tests/slurm.rs` does the same through a real `sbatch`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;
use common::same_tree;

fn pmp_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pmp"))
        .current_dir(dir)
        .env_remove("SLURM_CPUS_PER_TASK")
        .args(args)
        .output()
        .expect("pmp runs")
}

fn ok(o: Output) -> Output {
    assert!(
        o.status.success(),
        "pmp failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn err(o: Output) -> String {
    assert_eq!(o.status.code(), Some(1), "expected an error");
    let e = String::from_utf8_lossy(&o.stderr).to_string();
    assert_eq!(e.trim().lines().count(), 1, "one line: {e}");
    e
}

fn scratch(name: &str) -> PathBuf {
    common::scratch("shards", name)
}

const TRAIN: [&str; 6] = ["train", "--runs", "5", "--episodes", "40", "--seed"];

fn train(dir: &Path, seed: &str, extra: &[&str]) -> Output {
    let mut args: Vec<&str> = TRAIN.to_vec();
    args.push(seed);
    args.extend(["--out", "r"]);
    args.extend(extra);
    pmp_in(dir, &args)
}

#[test]
fn a_training_split_in_three_and_merged_is_the_unsplit_training() {
    let (whole, split) = (scratch("whole"), scratch("split"));
    ok(train(&whole, "3", &["--threads", "2"]));
    // Shards with different thread counts: results do not depend on them.
    for (k, threads) in [("1/3", "1"), ("2/3", "2"), ("3/3", "1")] {
        ok(train(&split, "3", &["--shard", k, "--threads", threads]));
        assert!(!split.join("r").exists(), "a shard writes no results");
    }
    // Shard K holds the runs K-1, K-1+3, ...
    let in_shard = |k: usize| -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(split.join(format!("r.shards/{k}-of-3")))
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().to_string())
            .filter(|n| n.starts_with("run_"))
            .collect();
        v.sort();
        v
    };
    assert_eq!(in_shard(1), ["run_0000.json", "run_0003.json"]);
    assert_eq!(in_shard(2), ["run_0001.json", "run_0004.json"]);
    assert_eq!(in_shard(3), ["run_0002.json"]);
    ok(train(
        &split,
        "3",
        &["--merge-shards", "3", "--threads", "2"],
    ));
    same_tree(&whole.join("r"), &split.join("r"));
    assert!(!split.join("r.shards").exists(), "the merged shards go");
    assert!(!split.join("r.partial").exists());
    for d in [whole, split] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn a_missing_shard_or_shards_of_two_settings_are_refused_and_a_rerun_shard_completes_the_merge() {
    let (whole, split) = (scratch("whole2"), scratch("split2"));
    ok(train(&whole, "4", &[]));
    ok(train(&split, "4", &["--shard", "1/3"]));
    ok(train(&split, "4", &["--shard", "3/3"]));
    let e = err(train(&split, "4", &["--merge-shards", "3"]));
    assert!(e.contains("shard 2/3 of r is missing"), "{e}");
    assert!(!split.join("r").exists(), "nothing written");
    // A shard from other settings (another seed) is named with the key that differs.
    ok(train(&split, "5", &["--shard", "2/3"]));
    let e = err(train(&split, "4", &["--merge-shards", "3"]));
    assert!(e.contains("shard 2/3") && e.contains("seed"), "{e}");
    assert!(!split.join("r").exists());
    // A shard from another build of pmp: the same settings, another source.
    std::fs::remove_dir_all(split.join("r.shards/2-of-3")).unwrap();
    ok(train(&split, "4", &["--shard", "2/3"]));
    let file = split.join("r.shards/2-of-3/settings.json");
    let text = std::fs::read_to_string(&file).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["pmp_source"] = serde_json::json!("0123456789abcdef");
    std::fs::write(&file, v.to_string()).unwrap();
    let e = err(train(&split, "4", &["--merge-shards", "3"]));
    assert!(e.contains("shard 2/3") && e.contains("source"), "{e}");
    // Shards of another split beside them.
    std::fs::remove_dir_all(split.join("r.shards/2-of-3")).unwrap();
    ok(train(&split, "4", &["--shard", "2/4"]));
    let e = err(train(&split, "4", &["--merge-shards", "3"]));
    assert!(e.contains("2-of-4"), "{e}");
    std::fs::remove_dir_all(split.join("r.shards/2-of-4")).unwrap();
    // A shard that failed part-way: its store has no completion mark.
    ok(train(&split, "4", &["--shard", "2/3"]));
    std::fs::remove_file(split.join("r.shards/2-of-3/complete.json")).unwrap();
    std::fs::remove_file(split.join("r.shards/2-of-3/run_0004.json")).unwrap();
    let e = err(train(&split, "4", &["--merge-shards", "3"]));
    assert!(e.contains("has not finished (1 of its 2 runs"), "{e}");
    // Run again alone, it resumes and completes; the merge then gives the unsplit bytes.
    ok(train(&split, "4", &["--shard", "2/3"]));
    ok(train(&split, "4", &["--merge-shards", "3"]));
    same_tree(&whole.join("r"), &split.join("r"));
    for d in [whole, split] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn a_whole_study_split_in_three_and_merged_is_the_unsplit_study() {
    let experiments = common::experiments();
    let (whole, split) = (scratch("study-whole"), scratch("study-split"));
    let study = common::quick_study(&experiments);
    ok(pmp_in(&whole, &study));
    for k in ["1/3", "2/3", "3/3"] {
        let mut a = study.to_vec();
        a.extend(["--shard", k]);
        ok(pmp_in(&split, &a));
    }
    assert!(!split.join("results/REPORT.md").exists());
    let mut a = study.to_vec();
    a.extend(["--merge-shards", "3"]);
    ok(pmp_in(&split, &a));
    same_tree(&whole.join("results"), &split.join("results"));
    for d in [whole, split] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn slurm_dry_run_prints_the_scripts_and_bad_commands_are_refused() {
    let d = scratch("dry");
    let o = ok(pmp_in(
        &d,
        &[
            "slurm",
            "--shards",
            "3",
            "--partition",
            "short",
            "--time",
            "01:00:00",
            "--dry-run",
            "--",
            "train",
            "--runs",
            "6",
            "--out",
            "r",
        ],
    ));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("#SBATCH --array=1-3"), "{text}");
    assert!(text.contains("#SBATCH --partition=short"));
    assert!(text.contains("--shard \"${SLURM_ARRAY_TASK_ID}/3\""));
    assert!(text.contains("--merge-shards 3"));
    assert!(text.contains("--dependency=afterok:"));
    assert!(
        std::fs::read_dir(&d).unwrap().next().is_none(),
        "a dry run writes nothing"
    );
    for (args, says) in [
        (vec!["slurm", "--", "evaluate"], "not `evaluate`"),
        (
            vec!["slurm", "--", "train", "--shard", "1/2"],
            "without --shard",
        ),
        (vec!["slurm", "--", "train", "--runs", "0"], "--runs"),
        (
            vec!["slurm", "--only", "4", "--shards", "3", "--", "train"],
            "--only 4",
        ),
        (
            vec![
                "slurm",
                "--sbatch",
                "/no/such/sbatch",
                "--",
                "train",
                "--out",
                "r",
            ],
            "was not found",
        ),
    ] {
        let e = err(pmp_in(&d, &args));
        assert!(e.contains(says), "{args:?}: {e}");
    }
    assert!(
        std::fs::read_dir(&d).unwrap().next().is_none(),
        "nothing written"
    );
    std::fs::remove_dir_all(d).unwrap();
}
