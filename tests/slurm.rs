//! `pmp slurm` on a real SLURM (issue 13): a study run here and the same study split into
//! three shards, submitted through `sbatch` and merged by a job that waits for them, give
//! the same bytes; a shard that fails is re-submitted alone and the merge then completes.
//!
//! Needs a running cluster (`scripts/slurm-local start`, which CI runs); without one the
//! test says so and passes, unless `PMP_REQUIRE_SLURM=1` (CI) makes that a failure.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

mod common;

fn pmp_in(dir: &Path, args: &[&str]) -> Output {
    let o = Command::new(env!("CARGO_BIN_EXE_pmp"))
        .current_dir(dir)
        .args(args)
        .output()
        .expect("pmp runs");
    assert!(
        o.status.success(),
        "pmp {args:?} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// Whether a SLURM cluster answers (a node idle or busy).
fn cluster_up() -> Result<(), String> {
    let o = Command::new("sinfo")
        .args(["-h", "-o", "%t"])
        .output()
        .map_err(|e| format!("sinfo cannot run ({e})"))?;
    let states = String::from_utf8_lossy(&o.stdout);
    if o.status.success()
        && states
            .lines()
            .any(|s| s.starts_with("idle") || s.starts_with("mix") || s.starts_with("alloc"))
    {
        Ok(())
    } else {
        Err(format!(
            "sinfo finds no node up ({})",
            String::from_utf8_lossy(&o.stderr).trim()
        ))
    }
}

/// Waits until no job of this name is queued or running.
fn wait_for(name: &str) {
    let start = Instant::now();
    loop {
        let o = Command::new("squeue")
            .args(["-h", "-n", name, "-o", "%i %T %r"])
            .output()
            .expect("squeue runs");
        let q = String::from_utf8_lossy(&o.stdout).to_string();
        if q.trim().is_empty() {
            return;
        }
        assert!(
            start.elapsed() < Duration::from_secs(600),
            "jobs still queued after 10 min: {q}"
        );
        std::thread::sleep(Duration::from_millis(500));
    }
}

fn scratch(name: &str) -> PathBuf {
    common::scratch("slurm", name)
}

#[test]
fn a_study_on_slurm_in_three_shards_is_the_study_run_here() {
    if let Err(why) = cluster_up() {
        if std::env::var("PMP_REQUIRE_SLURM").as_deref() == Ok("1") {
            panic!("PMP_REQUIRE_SLURM=1 but no SLURM cluster: {why}");
        }
        eprintln!("skipped: no SLURM cluster here ({why}); scripts/slurm-local start makes one");
        return;
    }
    let experiments = common::experiments();
    let study = common::quick_study(&experiments);
    let (here, cluster) = (scratch("here"), scratch("cluster"));
    pmp_in(&here, &study);
    let name = format!("pmp-test-{}", std::process::id());
    let mut args = vec!["slurm", "--shards", "3", "--cpus-per-task", "1", "--json"];
    args.extend(["--job-name", &name, "--"]);
    args.extend(study);
    let o = pmp_in(&cluster, &args);
    let jobs: serde_json::Value = serde_json::from_slice(&o.stdout).expect("--json prints JSON");
    assert_eq!(jobs["shards"], "1-3");
    assert!(jobs["array_job"].as_str().is_some_and(|j| !j.is_empty()));
    assert!(jobs["merge_job"].as_str().is_some_and(|j| !j.is_empty()));
    wait_for(&name);
    wait_for(&format!("{name}-merge"));
    assert!(
        cluster.join("results/REPORT.md").exists(),
        "the merge job wrote the report (logs in {})",
        cluster.join("results.slurm-via-point").display()
    );
    common::same_tree(&here.join("results"), &cluster.join("results"));
    assert!(cluster.join("results.slurm-via-point/shard-3.log").exists());
    // A submission sbatch refuses (a partition the cluster does not have) is an error
    // with sbatch's reason, and no job runs.
    let o = Command::new(env!("CARGO_BIN_EXE_pmp"))
        .current_dir(&cluster)
        .args(["slurm", "--partition", "no-such-partition", "--"])
        .args(["train", "--runs", "2", "--out", "refused"])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains("sbatch refused the job array") && e.contains("partition"),
        "{e}"
    );
    for d in [here, cluster] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn a_shard_that_failed_on_slurm_is_resubmitted_alone_and_the_merge_completes() {
    if cluster_up().is_err() {
        // The test above says why, or fails.
        return;
    }
    let train = ["train", "--runs", "5", "--episodes", "40", "--out", "r"];
    let (here, cluster) = (scratch("train-here"), scratch("train-cluster"));
    pmp_in(&here, &train);
    // Shard 2 cannot create its store: its array task fails, and the merge job with it.
    std::fs::create_dir_all(cluster.join("r.shards")).unwrap();
    std::fs::write(cluster.join("r.shards/2-of-3"), "in the way").unwrap();
    let name = format!("pmp-test-train-{}", std::process::id());
    let submit = |only: &[&str]| {
        let mut args = vec!["slurm", "--shards", "3", "--cpus-per-task", "1"];
        args.extend(["--job-name", &name]);
        args.extend(only);
        args.push("--");
        args.extend(train);
        pmp_in(&cluster, &args);
        wait_for(&name);
        wait_for(&format!("{name}-merge"));
    };
    submit(&[]);
    assert!(!cluster.join("r").exists(), "no merge without shard 2");
    assert!(cluster.join("r.shards/1-of-3/complete.json").exists());
    assert!(cluster.join("r.shards/3-of-3/complete.json").exists());
    std::fs::remove_file(cluster.join("r.shards/2-of-3")).unwrap();
    submit(&["--only", "2"]);
    common::same_tree(&here.join("r"), &cluster.join("r"));
    for d in [here, cluster] {
        std::fs::remove_dir_all(d).unwrap();
    }
}
