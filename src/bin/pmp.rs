//! `pmp`: the command line over the engine in the `pmp` library.

use anyhow::Result;
use clap::{Args, Parser, Subcommand};
use pmp::experiments::balance::{self, BalanceSettings};
use pmp::experiments::checkpoint::{MAX_SHARDS, Shard, Split};
use pmp::experiments::train::Algorithm;
use pmp::experiments::{
    self, MethodKind, TaskKind, evaluate, generalize, plan, read_config, train,
};
use pmp::output::OutDir;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

/// Planning Movement Primitives: learn, evaluate and compare movement primitives whose
/// parameters are an intrinsic cost function that a probabilistic planner (AICO) turns
/// into a feedback controller (Rückert, Neumann, Toussaint, Maass 2013).
#[derive(Parser, Debug)]
#[command(name = "pmp", version, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// The model a balancing PMP plans with.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum ModelChoice {
    /// The robot's known equations of motion.
    Analytic,
    /// PMP-M: a model each learning run learns by locally weighted regression.
    Lwr,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Learn a primitive's parameters with CMA-ES in independent runs (learning curves,
    /// policies, Table 1, summary).
    Train(TrainArgs),
    /// Roll a policy out many times on the noisy task (trajectories, variance, costs).
    Evaluate(EvaluateArgs),
    /// Run the planner once: the feedback controller (O_t, o_t) and the planned trajectory.
    Plan(PlanArgs),
    /// Apply a policy, unchanged, to new starts or targets (mean trajectories, via-point
    /// error, cost).
    Generalize(GeneralizeArgs),
    /// Regenerate every figure and table of a study from experiments/*.toml, with the
    /// paper's numbers beside ours: the via-point study (Figures 3-5, Table 1) in REPORT.md,
    /// the balancing robot (Figures 7-13, composition, re-planning, phases) in
    /// REPORT-balance.md.
    Reproduce(ReproduceArgs),
    /// Balancing task: replay open-loop torques after the push (trajectory, fall, cost).
    Simulate(SimulateArgs),
    /// Balancing task: two primitives at once by adding their intrinsic costs, against
    /// averaging their controllers: the learned push recovery plus the arm at a target
    /// at a time (falls, the arm's error, the cost over noisy roll-outs).
    Compose(ComposeArgs),
    /// Balancing task: the learned PMP re-planned from the measured state every k steps,
    /// against planning once and the learned DMP, on new arm starts, other pushes and a
    /// second push during the movement (falls, cost, time per re-plan).
    Replan(ReplanArgs),
    /// Balancing task: check the learned (LWR) model against the analytic robot, its
    /// q̈ and Jacobians on held-out roll-outs as the buffer grows, and a PMP planned on it.
    Model(ModelArgs),
    /// Compare trainings run by run: each run's best cost so far at budgets of episodes,
    /// its learned policy and its late falls; mean ± std, median and range over runs, and
    /// the Mann-Whitney test of the first training against each other (into
    /// results/compare unless --out). Example: pmp compare cap10=results/a cap20=results/b
    Compare(CompareArgs),
    /// Run a `train` or `reproduce` on a SLURM cluster: a job array of shards of its
    /// learning runs and a merge job after them, with the results of a run on one machine.
    /// Example: pmp slurm --shards 10 --partition short -- reproduce --task balance
    Slurm(SlurmArgs),
}

#[derive(Args, Debug)]
struct SlurmArgs {
    /// Shards (array tasks) the learning runs are split into.
    #[arg(long, value_name = "N", default_value_t = 4)]
    shards: usize,
    /// CPUs of each job; the command runs with as many threads unless it sets --threads.
    #[arg(long, value_name = "N", default_value_t = 2)]
    cpus_per_task: usize,
    /// The partition (sbatch --partition) [default: the cluster's].
    #[arg(long, value_name = "NAME")]
    partition: Option<String>,
    /// The time limit of each shard (sbatch --time, e.g. 02:00:00).
    #[arg(long, value_name = "TIME")]
    time: Option<String>,
    /// The time limit of the merge job.
    #[arg(long, value_name = "TIME")]
    merge_time: Option<String>,
    /// Memory of each job (sbatch --mem, e.g. 4G).
    #[arg(long, value_name = "SIZE")]
    mem: Option<String>,
    /// The account to charge (sbatch --account).
    #[arg(long, value_name = "NAME")]
    account: Option<String>,
    /// A further sbatch option for both jobs, as sbatch takes it (repeatable):
    /// --sbatch-option=--qos=normal
    #[arg(
        long = "sbatch-option",
        value_name = "OPTION",
        allow_hyphen_values = true
    )]
    sbatch_option: Vec<String>,
    /// The jobs' name [default: pmp-<command>].
    #[arg(long, value_name = "NAME")]
    job_name: Option<String>,
    /// Re-submit only these shards (e.g. 3 or 2,5), with a merge job after them.
    #[arg(long, value_name = "K,...", value_delimiter = ',')]
    only: Option<Vec<usize>>,
    /// Where the scripts and the jobs' logs go, beside the results [default: <out>.slurm
    /// for train, <out>.slurm-<task> for reproduce].
    #[arg(long, value_name = "DIR")]
    scripts: Option<PathBuf>,
    /// The sbatch to run.
    #[arg(long, value_name = "PROGRAM", default_value = "sbatch")]
    sbatch: PathBuf,
    /// Print the scripts and the sbatch commands; write and submit nothing.
    #[arg(long)]
    dry_run: bool,
    /// Print the submitted jobs' ids and folders as JSON on standard output.
    #[arg(long)]
    json: bool,
    /// The pmp command to split (`train …` or `reproduce …`), after `--`.
    #[arg(last = true, required = true, value_name = "COMMAND")]
    command: Vec<String>,
}

#[derive(Args, Debug)]
struct ComposeArgs {
    /// A TOML file of compose settings; flags given here override it.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// The push-recovery PMP [default: the trained one].
    #[arg(long, value_name = "FILE")]
    policy: Option<String>,
    /// When the arm is to be at its target, s [default: 2].
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    arm_time: Option<f64>,
    /// The arm's targets, rad [default: -1 -0.5 0.5 1 1.5 2].
    #[arg(long, value_name = "A", num_args = 1.., allow_negative_numbers = true)]
    arm_target: Option<Vec<f64>>,
    /// The log10 precision of the arm's via-point [default: 4].
    #[arg(long, value_name = "P", allow_hyphen_values = true)]
    arm_precision: Option<f64>,
    /// The arm primitive's weight in the sum [default: 1].
    #[arg(long, value_name = "W", allow_hyphen_values = true)]
    weight: Option<f64>,
    /// Noisy roll-outs per target and method [default: 100].
    #[arg(long, value_name = "N")]
    rollouts: Option<usize>,
    /// The seed of the roll-out noise [default: 1].
    #[arg(long, value_name = "S")]
    seed: Option<u64>,
    #[command(flatten)]
    common: Common,
}

#[derive(Args, Debug)]
struct ReplanArgs {
    /// A TOML file of replan settings; flags given here override it.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// The learned PMP [default: the trained one].
    #[arg(long, value_name = "FILE")]
    policy: Option<String>,
    /// The learned DMP to compare with [default: the trained one; "" for none].
    #[arg(long, value_name = "FILE")]
    dmp_policy: Option<String>,
    /// Re-planning intervals k, control steps [default: 5 10 25 50].
    #[arg(long, value_name = "K", num_args = 1..)]
    every: Option<Vec<usize>>,
    /// Noisy roll-outs per setting and method [default: 20].
    #[arg(long, value_name = "N")]
    rollouts: Option<usize>,
    /// The seed of the roll-out noise [default: 1].
    #[arg(long, value_name = "S")]
    seed: Option<u64>,
    #[command(flatten)]
    common: Common,
}

#[derive(Args, Debug)]
struct ModelArgs {
    /// A TOML file of model-check settings (`points`, `train_rollouts`, `test_rollouts`,
    /// `plan_rollouts`, `seed`, an `[lwr]` table).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// The seed of the data's noise and pushes [default: 1].
    #[arg(long, value_name = "SEED")]
    seed: Option<u64>,
    #[command(flatten)]
    common: Common,
}

#[derive(Args, Debug)]
struct CompareArgs {
    /// The trainings, each `LABEL=PATH` or `PATH` (labelled by its name): a training's
    /// results folder, or a `*_runs.csv` table that `pmp compare` wrote (as in docs/data).
    /// The first is tested against each other.
    #[arg(required = true, value_name = "[LABEL=]PATH")]
    trainings: Vec<String>,
    /// The budgets of episodes at which each run's best cost so far is read.
    #[arg(
        long,
        value_name = "N,N,...",
        value_delimiter = ',',
        default_value = "100,300,1000,2000"
    )]
    budgets: Vec<usize>,
    /// The title of best_so_far.png [default: Best cost so far over <largest budget> episodes].
    #[arg(long, value_name = "TEXT")]
    title: Option<String>,
    #[command(flatten)]
    common: Common,
}

#[derive(Args, Debug)]
struct SimulateArgs {
    /// A TOML file of simulate settings; flags given here override it.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// The task (only balance has a simulator to replay) [default: balance].
    #[arg(long, value_enum)]
    task: Option<TaskKind>,
    /// The push, N s; negative pushes the other way (Figure 13) [default: 25].
    #[arg(long, value_name = "F", allow_hyphen_values = true)]
    force: Option<f64>,
    /// The arm's angle before the push, rad [default: 0].
    #[arg(long, value_name = "A", allow_hyphen_values = true)]
    arm_start: Option<f64>,
    /// `zero` or a CSV of torques, one row per control step (T - 1 = 499), one column per
    /// joint (arm, hip, knee, ankle), optionally after a `t` column [default: zero].
    #[arg(long, value_name = "FILE|zero")]
    controls: Option<String>,
    #[command(flatten)]
    common: Common,
}

#[derive(Args, Debug)]
struct ReproduceArgs {
    /// The task whose study to reproduce.
    #[arg(long, value_enum, default_value_t = TaskKind::ViaPoint)]
    task: TaskKind,
    /// The folder of experiment configs.
    #[arg(long, value_name = "DIR", default_value = "experiments")]
    experiments: PathBuf,
    /// The results folder.
    #[arg(long, value_name = "DIR", default_value = "results")]
    out: PathBuf,
    /// A shortened run (3 runs, a tenth of the episodes): checks the pipeline, not the figures.
    #[arg(long)]
    quick: bool,
    /// Worker threads for training; results do not depend on it [default: all cores].
    #[arg(long, value_name = "N")]
    threads: Option<usize>,
    /// Balance: keep the trainings, and the re-planning study, whose summary.json is already
    /// in the results folder (made with the same settings).
    #[arg(long)]
    reuse: bool,
    /// Balance: only this learning-curve figure (figure9 is Figures 9 and 13), from the
    /// trainings its panels draw (with --reuse, those already in the results folder are
    /// kept), with their rows of the report in REPORT-<figure>.md.
    #[arg(long, value_enum, value_name = "FIGURE")]
    figure: Option<pmp::experiments::reproduce_balance::LearningFigure>,
    /// Print the report as JSON on standard output.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    split: SplitArgs,
}

#[derive(Args, Debug)]
struct GeneralizeArgs {
    /// A TOML file of generalize settings; flags given here override it.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// The task [default: via-point].
    #[arg(long, value_enum)]
    task: Option<TaskKind>,
    /// The movement primitive [default: pmp].
    #[arg(long, value_enum)]
    method: Option<MethodKind>,
    /// `optimal`, `imitation` (DMP only) or a policy file [default: optimal].
    #[arg(long, value_name = "optimal|imitation|FILE")]
    policy: Option<String>,
    #[command(flatten)]
    robot: RobotControllerArgs,
    /// New start positions φ_1.
    #[arg(long, value_name = "PHI", num_args = 1.., allow_negative_numbers = true)]
    start: Option<Vec<f64>>,
    /// New target positions φ_T.
    #[arg(long, value_name = "PHI", num_args = 1.., allow_negative_numbers = true)]
    target: Option<Vec<f64>>,
    /// Task noise σ (via-point: for the expected cost [default: 20]; balance [default: 10]).
    #[arg(long, value_name = "SIGMA", allow_hyphen_values = true)]
    noise: Option<f64>,
    /// Balance: final arm angles to reach with the learned policy (Figure 10).
    #[arg(long, value_name = "A", num_args = 1.., allow_negative_numbers = true)]
    arm_target: Option<Vec<f64>>,
    /// Balance: initial arm angles to start from and be pushed (Figure 11).
    #[arg(long, value_name = "A", num_args = 1.., allow_negative_numbers = true)]
    arm_start: Option<Vec<f64>>,
    /// Balance: noisy roll-outs per setting [default: 100].
    #[arg(long, value_name = "N")]
    rollouts: Option<usize>,
    /// Balance: the seed of the roll-out noise [default: 1].
    #[arg(long, value_name = "S")]
    seed: Option<u64>,
    /// Balance: the robot's sines and cosines: `libm`, glibc's (the default, with which
    /// every published result was made; pmp computes them itself where the build has FMA),
    /// or `portable`, pmp's own in plain IEEE operations (the same numbers on every
    /// platform, within an ulp of glibc's) [default: libm].
    #[arg(long, value_enum, value_name = "SINE")]
    sine: Option<pmp::dynamics::Sine>,
    /// Balance: how the planner's linearisations differentiate the robot: `duals` (the
    /// default) or `closed-form` (see `pmp train --help`) [default: duals].
    #[arg(long, value_enum, value_name = "FORM")]
    jacobians: Option<pmp::dynamics::Jacobians>,
    /// Balance: the ankle's valid range is [-A, A] rad, leaving it a fall [default: 0.6].
    #[arg(long, value_name = "A", allow_hyphen_values = true)]
    ankle_range: Option<f64>,
    #[command(flatten)]
    common: Common,
}

/// The balancing PMP's planning flags of `plan`, `evaluate` and `generalize`.
#[derive(Args, Debug)]
struct PlanOnArgs {
    /// Balance PMP: plan on the model a PMP-M training learned (its
    /// `models/run_XX_model.csv`) instead of the analytic one.
    #[arg(long, value_name = "FILE")]
    model: Option<PathBuf>,
    /// Balance PMP: add another PMP's intrinsic cost to the policy's, `FILE[:WEIGHT]`
    /// (weight 1 by default; repeatable): one plan for both primitives (composition).
    #[arg(long = "with", value_name = "FILE[:WEIGHT]")]
    with: Vec<String>,
}

impl PlanOnArgs {
    /// An error naming the first flag given when the task is not the robot.
    fn only_on_balance(&self, balance: bool) -> Result<()> {
        if self.model.is_some() && !balance {
            anyhow::bail!("--model applies to the balance task (a PMP-M training's model)");
        }
        if !self.with.is_empty() && !balance {
            anyhow::bail!("--with applies to the balance task's PMPs");
        }
        Ok(())
    }
}

/// How `evaluate` and `generalize` run a balancing controller: [`PlanOnArgs`], re-planning
/// and a second push.
#[derive(Args, Debug)]
struct RobotControllerArgs {
    #[command(flatten)]
    plan_on: PlanOnArgs,
    /// Balance PMP: re-plan from the measured state every K control steps (the via-points
    /// keep their times; warm-started from the rest of the last plan) [default: plan once].
    #[arg(long, value_name = "K")]
    replan_every: Option<usize>,
    /// Balance: a second, unexpected push during the movement: its time (s) and F (N s).
    #[arg(long, value_names = ["S", "F"], num_args = 2, allow_negative_numbers = true)]
    second_push: Option<Vec<f64>>,
}

impl RobotControllerArgs {
    /// An error naming the first flag given when the task is not the robot.
    fn only_on_balance(&self, balance: bool) -> Result<()> {
        self.plan_on.only_on_balance(balance)?;
        if (self.replan_every.is_some() || self.second_push.is_some()) && !balance {
            anyhow::bail!("--replan-every and --second-push belong to the balance task");
        }
        Ok(())
    }

    /// The flags given, over the settings of a config file (or the defaults).
    fn apply(&self, s: &mut BalanceSettings) {
        if self.plan_on.model.is_some() {
            s.model = self.plan_on.model.clone();
        }
        if !self.plan_on.with.is_empty() {
            s.with = self.plan_on.with.clone();
        }
        if self.replan_every.is_some() {
            s.replan_every = self.replan_every;
        }
        if let Some(v) = &self.second_push {
            s.second_push = Some([v[0], v[1]]);
        }
    }
}

#[derive(Args, Debug)]
struct Common {
    /// Print the summary as JSON on standard output.
    #[arg(long)]
    json: bool,
    /// Output folder [default: results/<command>-<task>-<method>].
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
}

/// Splitting a study across machines (what `pmp slurm` runs on each node).
#[derive(Args, Debug)]
struct SplitArgs {
    /// Compute only shard K of N of the learning runs, into <out>.shards/K-of-N (resumed if
    /// run again); nothing else is written. Results do not depend on how a study is split.
    #[arg(long, value_name = "K/N", conflicts_with = "merge_shards")]
    shard: Option<Shard>,
    /// Write the results from the runs of N shards (each checked: present, finished, same
    /// settings, version and source), computing no learning run: the bytes of an unsplit run.
    #[arg(long, value_name = "N")]
    merge_shards: Option<usize>,
}

impl SplitArgs {
    fn split(&self) -> Result<Split> {
        Ok(match (self.shard, self.merge_shards) {
            (Some(k), _) => Split::Shard(k),
            (None, Some(n)) if n == 0 || n > MAX_SHARDS => {
                anyhow::bail!("--merge-shards must be from 1 to {MAX_SHARDS}, not {n}")
            }
            (None, Some(n)) => Split::Merge(n),
            (None, None) => Split::Whole,
        })
    }
}

#[derive(Args, Debug)]
struct TrainArgs {
    /// A TOML file of train settings (experiments/*.toml); flags given here override it.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// The task [default: via-point].
    #[arg(long, value_enum)]
    task: Option<TaskKind>,
    /// The movement primitive [default: pmp].
    #[arg(long, value_enum)]
    method: Option<MethodKind>,
    /// The policy-search algorithm (pi2: DMP weights only) [default: cma].
    #[arg(long, value_enum)]
    algorithm: Option<Algorithm>,
    /// Task noise σ (via-point: on the commanded acceleration [default: 20]; balance: on
    /// the torques, N m [default: 10]).
    #[arg(long, value_name = "SIGMA", allow_hyphen_values = true)]
    noise: Option<f64>,
    /// Balance: the push, N s (negative: the other way, Figure 13) [default: 25].
    #[arg(long, value_name = "F", allow_hyphen_values = true)]
    force: Option<f64>,
    /// Balance: fix the via-points' velocities at 0 instead of learning them.
    #[arg(long)]
    fix_via_velocities: bool,
    /// Balance PMP: the number of phases N, N - 1 of them ending at a learned via-point
    /// (21 N - 9 parameters) [default: 2, the paper's].
    #[arg(long, value_name = "N")]
    phases: Option<usize>,
    /// Balance PMP: re-plan from the measured state every K steps in every roll-out,
    /// learning included (each episode then takes 10-50 times longer) [default: plan once].
    #[arg(long, value_name = "K")]
    replan_every: Option<usize>,
    /// Balance PMP: the model the planner plans with; `lwr` is PMP-M, each run learning
    /// its own by locally weighted regression, with 10 demonstrations and plans inside a
    /// trust region on the states of its best roll-out (a config's `[model_learning]` sets
    /// its details; README, "PMP-M") [default: analytic].
    #[arg(long, value_enum, value_name = "MODEL")]
    model: Option<ModelChoice>,
    /// Balance: the ankle's valid range is [-A, A] rad, leaving it a fall [default: 0.6].
    #[arg(long, value_name = "A", allow_hyphen_values = true)]
    ankle_range: Option<f64>,
    /// Independent learning runs [default: via-point 15, balance 10].
    #[arg(long, value_name = "N", allow_negative_numbers = true)]
    runs: Option<usize>,
    /// Episodes (evaluated parameter vectors) per run [default: via-point 2000, balance
    /// 1000; a balance PMP episode takes 20-60 ms of one core by the machine, so 10 x 1000
    /// takes 2-5 min on 2 cores].
    #[arg(long, value_name = "N", allow_negative_numbers = true)]
    episodes: Option<usize>,
    /// Roll-outs averaged per evaluation [default: via-point 20 with noise, 1 without; balance 10].
    #[arg(long, value_name = "K", allow_negative_numbers = true)]
    rollouts_per_eval: Option<usize>,
    /// Seed of every random stream [default: 1].
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    seed: Option<u64>,
    /// Worker threads; results do not depend on it [default: all cores].
    #[arg(long, value_name = "N", allow_negative_numbers = true)]
    threads: Option<usize>,
    /// PMP within-phase state weight κ [default: 0].
    #[arg(long, value_name = "KAPPA", allow_hyphen_values = true)]
    kappa: Option<f64>,
    /// CMA-ES exploration rate, relative to the parameter box [default: 0.1 PMP, 0.05 DMP].
    #[arg(long, value_name = "RATE", allow_hyphen_values = true)]
    exploration: Option<f64>,
    /// Balance: the robot's sines and cosines: `libm`, glibc's (the default, with which
    /// every published result was made; pmp computes them itself where the build has FMA),
    /// or `portable`, pmp's own in plain IEEE operations (the same numbers on every
    /// platform, within an ulp of glibc's) [default: libm].
    #[arg(long, value_enum, value_name = "SINE")]
    sine: Option<pmp::dynamics::Sine>,
    /// Balance: how the planner's linearisations differentiate the robot: `duals`, the
    /// Newton-Euler pass on dual numbers (the default, with which every published result
    /// was made), or `closed-form`, the Lagrangian's derivatives by hand (the same
    /// Jacobians up to rounding, in less time; every plan's last bits differ) [default: duals].
    #[arg(long, value_enum, value_name = "FORM")]
    jacobians: Option<pmp::dynamics::Jacobians>,
    /// Balance PMP: the planner's cap on sweeps per stage (soft, then hard limits) in the
    /// training's plans, 1..=10000 [default: 10; `pmp evaluate`, `generalize` and `plan` use 20].
    #[arg(long, value_name = "N", allow_negative_numbers = true)]
    planner_sweeps: Option<usize>,
    #[command(flatten)]
    common: Common,
    #[command(flatten)]
    split: SplitArgs,
}

#[derive(Args, Debug)]
struct EvaluateArgs {
    /// A TOML file of evaluate settings; flags given here override it.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// The task [default: via-point].
    #[arg(long, value_enum)]
    task: Option<TaskKind>,
    /// The movement primitive [default: pmp].
    #[arg(long, value_enum)]
    method: Option<MethodKind>,
    /// `optimal` (PMP: the hand-set row of Table 1; DMP: the best DMP found from an
    /// imitation of the optimal PMP), `imitation` (DMP only) or a policy file [default: optimal].
    /// Balance: a policy file [default: the trained one], or the baselines `linear` (LQR
    /// about upright) and `extrinsic` (AICO on eq. 6).
    #[arg(long, value_name = "optimal|imitation|linear|extrinsic|FILE")]
    policy: Option<String>,
    #[command(flatten)]
    robot: RobotControllerArgs,
    /// Number of roll-outs [default: via-point 1000, balance 100].
    #[arg(long, value_name = "N", allow_negative_numbers = true)]
    rollouts: Option<usize>,
    /// Task noise σ [default: via-point 20, balance 10 N m].
    #[arg(long, value_name = "SIGMA", allow_hyphen_values = true)]
    noise: Option<f64>,
    /// Seed of the roll-out noise [default: 1].
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    seed: Option<u64>,
    /// Override the policy's within-phase state weight κ.
    #[arg(long, value_name = "KAPPA", allow_hyphen_values = true)]
    kappa: Option<f64>,
    /// Balance: the push (N s) [default: 25].
    #[arg(long, value_name = "F", allow_hyphen_values = true)]
    force: Option<f64>,
    /// Balance: the ankle's valid range is [-A, A] rad, leaving it a fall [default: 0.6].
    #[arg(long, value_name = "A", allow_hyphen_values = true)]
    ankle_range: Option<f64>,
    /// Balance: the robot's sines and cosines: `libm`, glibc's (the default, with which
    /// every published result was made; pmp computes them itself where the build has FMA),
    /// or `portable`, pmp's own in plain IEEE operations (the same numbers on every
    /// platform, within an ulp of glibc's) [default: libm].
    #[arg(long, value_enum, value_name = "SINE")]
    sine: Option<pmp::dynamics::Sine>,
    /// Balance: how the planner's linearisations differentiate the robot: `duals` (the
    /// default) or `closed-form` (see `pmp train --help`) [default: duals].
    #[arg(long, value_enum, value_name = "FORM")]
    jacobians: Option<pmp::dynamics::Jacobians>,
    /// Balance: the arm's angle before the push [default: 0].
    #[arg(long, value_name = "A", allow_hyphen_values = true)]
    arm_start: Option<f64>,
    #[command(flatten)]
    common: Common,
}

#[derive(Args, Debug)]
struct PlanArgs {
    /// A TOML file of plan settings; flags given here override it.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// The task [default: via-point].
    #[arg(long, value_enum)]
    task: Option<TaskKind>,
    /// `optimal` (via-point: the hand-set row of the paper's Table 1; balance: the trained
    /// PMP) or a policy file [default: optimal].
    #[arg(long, value_name = "optimal|FILE")]
    policy: Option<String>,
    #[command(flatten)]
    plan_on: PlanOnArgs,
    /// Via-point: task noise σ, for the expected cost in the summary [default: 20].
    #[arg(long, value_name = "SIGMA", allow_hyphen_values = true)]
    noise: Option<f64>,
    /// Override the policy's within-phase state weight κ.
    #[arg(long, value_name = "KAPPA", allow_hyphen_values = true)]
    kappa: Option<f64>,
    /// Balance: the push, N s [default: 25].
    #[arg(long, value_name = "F", allow_hyphen_values = true)]
    force: Option<f64>,
    /// Balance: the arm's angle before the push, rad [default: 0].
    #[arg(long, value_name = "A", allow_hyphen_values = true)]
    arm_start: Option<f64>,
    /// Balance: the arm's angle in the final (rest) via-point, rad [default: 0].
    #[arg(long, value_name = "A", allow_hyphen_values = true)]
    arm_target: Option<f64>,
    /// Balance: the ankle's valid range is [-A, A] rad [default: 0.6].
    #[arg(long, value_name = "A", allow_hyphen_values = true)]
    ankle_range: Option<f64>,
    /// Balance: coarse to fine, a first plan on a grid F times coarser in time whose
    /// controller gives the fine plan its first trajectory (F = 2 halves plan b's time;
    /// README, "Speed") [default: 1, off].
    #[arg(long, value_name = "F")]
    coarse: Option<usize>,
    /// Balance: a step keeps its model's linearisation where its point has moved by at
    /// most TOL (relative, max norm) since it was made (1e-6 saves plan b a further
    /// sixth) [default: 0, only where it has not moved].
    #[arg(long, value_name = "TOL", allow_hyphen_values = true)]
    keep_linearisations: Option<f64>,
    /// Balance: short first, a first plan over the first S seconds only, its last state
    /// paying the final via-point's cost, then the whole plan from it (S a little past
    /// the end of the movement: 1.2 for plan b, whose first phase ends at 1 s, more than
    /// halves its time; takes the place of --coarse) [default: off].
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    short_first: Option<f64>,
    /// Balance: how the planner's linearisations differentiate the robot: `duals` (the
    /// default) or `closed-form` (see `pmp train --help`) [default: duals].
    #[arg(long, value_enum, value_name = "FORM")]
    jacobians: Option<pmp::dynamics::Jacobians>,
    #[command(flatten)]
    common: Common,
}

/// Prints JSON on standard output; a reader that closed the pipe early is not an error.
fn print_json<S: serde::Serialize>(value: &S) -> Result<()> {
    use std::io::Write;
    let text = serde_json::to_string_pretty(value)?;
    match writeln!(std::io::stdout().lock(), "{text}") {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => Ok(r?),
    }
}

/// Publishes the results folder, then reports it (or prints the summary as JSON).
fn finish<S: serde::Serialize>(summary: S, common: &Common, dir: OutDir) -> Result<()> {
    let path = dir.commit()?;
    report(summary, common, &path)
}

fn report<S: serde::Serialize>(summary: S, common: &Common, path: &std::path::Path) -> Result<()> {
    if common.json {
        print_json(&summary)?;
    } else {
        say(&format!("wrote {}", path.display()));
    }
    Ok(())
}

/// A line on standard error; a closed or full standard error is not worth a panic.
/// Text on standard output (a closed pipe is not an error).
fn say_out(text: &str) -> Result<()> {
    use std::io::Write;
    match writeln!(std::io::stdout().lock(), "{text}") {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => Ok(r?),
    }
}

fn say(line: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr().lock(), "{line}");
}

fn train_cmd(a: TrainArgs) -> Result<()> {
    let s = train_settings(&a)?;
    let progress = std::io::stderr().is_terminal();
    let (_, summary) = match a.split.split()? {
        Split::Whole => train::train_into(&s, progress)?,
        Split::Merge(n) => train::train_merged(&s, n, 0, progress)?,
        Split::Shard(k) => {
            train::train_shard(&s, k, 0, progress)?;
            let dir = k.dir(&s.out_dir());
            if a.common.json {
                print_json(&serde_json::json!({ "shard": k.to_string(), "runs": dir }))?;
            } else {
                say(&format!("shard {k}: its runs are in {}", dir.display()));
            }
            return Ok(());
        }
    };
    report(summary, &a.common, &s.out_dir())
}

/// The settings of `pmp train`: its config, then its flags.
fn train_settings(a: &TrainArgs) -> Result<train::TrainSettings> {
    let mut s = match &a.config {
        Some(p) => train::TrainSettings::from_config(p, a.task)?,
        None => train::TrainSettings::for_task(a.task.unwrap_or(TaskKind::ViaPoint)),
    };
    macro_rules! set { ($($f:ident),*) => { $( if let Some(v) = a.$f { s.$f = v; } )* } }
    set!(
        task,
        method,
        algorithm,
        runs,
        episodes,
        seed,
        kappa,
        force,
        ankle_range,
        phases,
        sine,
        jacobians
    );
    if a.replan_every.is_some() {
        s.replan_every = a.replan_every;
    }
    if a.noise.is_some() {
        s.noise = a.noise;
    }
    if a.exploration.is_some() {
        s.exploration = a.exploration;
    }
    if a.planner_sweeps.is_some() {
        s.planner_sweeps = a.planner_sweeps;
    }
    if a.fix_via_velocities {
        s.via_velocities = false;
    }
    match a.model {
        Some(ModelChoice::Lwr) if s.model_learning.is_none() => {
            s.model_learning = Some(Default::default());
        }
        Some(ModelChoice::Analytic) => s.model_learning = None,
        _ => {}
    }
    if a.rollouts_per_eval.is_some() {
        s.rollouts_per_eval = a.rollouts_per_eval;
    }
    if a.threads.is_some() {
        s.threads = a.threads;
    }
    if a.common.out.is_some() {
        s.out = a.common.out.clone();
    }
    s.validate()?;
    Ok(s)
}

/// The last part of a path (`""` for none).
fn file_name(p: &std::path::Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default()
}

/// `pmp slurm`: the command checked here as its shards would check it, then the scripts
/// written (or printed) and submitted.
fn slurm_cmd(a: SlurmArgs) -> Result<()> {
    let parsed = Cli::try_parse_from(std::iter::once("pmp".to_string()).chain(a.command.clone()))
        .map_err(|e| {
        let text = e.to_string();
        let first = text.lines().next().unwrap_or("bad arguments");
        anyhow::anyhow!(
            "the command to run on the cluster: {}",
            first.trim_start_matches("error: ")
        )
    })?;
    let (what, out, default_scripts) = match &parsed.command {
        Command::Train(t) => {
            if t.split.shard.is_some() || t.split.merge_shards.is_some() {
                anyhow::bail!(
                    "give the command without --shard or --merge-shards: pmp slurm adds them"
                );
            }
            let s = train_settings(t)?;
            let out = s.out_dir();
            pmp::output::check_target(&out)?;
            (
                "train",
                out.clone(),
                out.with_file_name(format!("{}.slurm", file_name(&out))),
            )
        }
        Command::Reproduce(r) => {
            if r.split.shard.is_some() || r.split.merge_shards.is_some() {
                anyhow::bail!(
                    "give the command without --shard or --merge-shards: pmp slurm adds them"
                );
            }
            let s = experiments::reproduce::ReproduceSettings {
                experiments: r.experiments.clone(),
                out: r.out.clone(),
                quick: r.quick,
                threads: r.threads,
                progress: false,
                split: Split::Whole,
            };
            match r.task {
                TaskKind::ViaPoint => s.check_configs()?,
                TaskKind::Balance => experiments::reproduce_balance::check_configs(&s)?,
            }
            let task = match r.task {
                TaskKind::ViaPoint => "via-point",
                TaskKind::Balance => "balance",
            };
            (
                "reproduce",
                r.out.clone(),
                r.out
                    .with_file_name(format!("{}.slurm-{task}", file_name(&r.out))),
            )
        }
        _ => anyhow::bail!(
            "pmp slurm splits `train` and `reproduce`, not `{}`",
            a.command.first().map_or("", |c| c.as_str())
        ),
    };
    let workdir = std::env::current_dir()?;
    let absolute = |p: PathBuf| if p.is_absolute() { p } else { workdir.join(p) };
    let s = pmp::slurm::SlurmSettings {
        shards: a.shards,
        partition: a.partition,
        time: a.time,
        merge_time: a.merge_time,
        cpus_per_task: a.cpus_per_task,
        mem: a.mem,
        account: a.account,
        sbatch_options: a.sbatch_option,
        job_name: a.job_name.unwrap_or_else(|| format!("pmp-{what}")),
        only: a.only,
        scripts: absolute(a.scripts.unwrap_or(default_scripts)),
        pmp: std::env::current_exe()?,
        workdir: workdir.clone(),
        command: a.command,
    };
    s.validate()?;
    if a.dry_run {
        let [array, merge] = s.sbatch_lines();
        say_out(&format!(
            "# shards.sbatch\n{}\n# merge.sbatch\n{}\n# submitted with\n{array}\n{merge}",
            s.array_script(),
            s.merge_script()
        ))?;
        return Ok(());
    }
    let jobs = pmp::slurm::submit(&s, &a.sbatch)?;
    if a.json {
        return print_json(&serde_json::json!({
            "array_job": jobs.array_job,
            "merge_job": jobs.merge_job,
            "shards": s.array(),
            "scripts": s.scripts,
            "results": absolute(out),
        }));
    }
    say_out(&format!(
        "submitted shards {} of {} as job {} and their merge as job {}; logs in {}; results in {} \
         (squeue -j {},{})",
        s.array(),
        s.shards,
        jobs.array_job,
        jobs.merge_job,
        s.scripts.display(),
        absolute(out).display(),
        jobs.array_job,
        jobs.merge_job
    ))
}

/// A command's settings: its config file's, else the defaults.
fn config_or_default<T: Default + for<'de> serde::Deserialize<'de>>(
    config: &Option<PathBuf>,
) -> Result<T> {
    match config {
        Some(p) => read_config(p),
        None => Ok(T::default()),
    }
}

/// The task of a command: the flag, else the config file's `task` key.
fn task_of(flag: Option<TaskKind>, config: &Option<PathBuf>) -> Result<Option<TaskKind>> {
    match (flag, config) {
        (Some(t), _) => Ok(Some(t)),
        (None, Some(p)) => experiments::config_task(p),
        (None, None) => Ok(None),
    }
}

fn evaluate_cmd(a: EvaluateArgs) -> Result<()> {
    let balance = task_of(a.task, &a.config)? == Some(TaskKind::Balance);
    a.robot.only_on_balance(balance)?;
    if balance {
        let mut s: BalanceSettings = config_or_default(&a.config)?;
        macro_rules! set { ($($f:ident),*) => { $( if let Some(v) = a.$f.clone() { s.$f = v; } )* } }
        set!(
            method,
            policy,
            rollouts,
            noise,
            seed,
            force,
            arm_start,
            ankle_range,
            sine,
            jacobians
        );
        if a.kappa.is_some() {
            anyhow::bail!(
                "--kappa applies to the via-point task; a balance policy file carries its own κ"
            );
        }
        a.robot.apply(&mut s);
        if a.policy.is_none() && a.config.is_none() {
            s.policy = balance::default_policy(s.method).to_string();
        }
        // One rule: results/evaluate-balance-<method>, a baseline under its own name.
        let label = match balance::Baseline::from_name(&s.policy) {
            Some(_) => s.policy.clone(),
            None => s.method.to_string(),
        };
        let dir = OutDir::staged(
            a.common
                .out
                .clone()
                .or(s.out.clone())
                .unwrap_or_else(|| PathBuf::from(format!("results/evaluate-balance-{label}"))),
        )?;
        let e = balance::evaluate(&s)?;
        let summary = balance::write_evaluation(&s, &e, &dir)?;
        return finish(summary, &a.common, dir);
    }
    for (flag, given) in [
        ("--force", a.force.is_some()),
        ("--ankle-range", a.ankle_range.is_some()),
        ("--arm-start", a.arm_start.is_some()),
        ("--sine", a.sine.is_some()),
        ("--jacobians", a.jacobians.is_some()),
    ] {
        if given {
            anyhow::bail!("{flag} is a balance setting; the via-point task has none");
        }
    }
    let mut s: evaluate::EvaluateSettings = config_or_default(&a.config)?;
    macro_rules! set { ($($f:ident),*) => { $( if let Some(v) = a.$f { s.$f = v; } )* } }
    set!(task, method, policy, rollouts, noise, seed);
    if a.kappa.is_some() {
        s.kappa = a.kappa;
    }
    if a.common.out.is_some() {
        s.out = a.common.out.clone();
    }
    let dir = OutDir::staged(s.out_dir())?;
    let result = evaluate::run(&s)?;
    let summary = evaluate::write(&result, &dir)?;
    finish(summary, &a.common, dir)
}

fn plan_cmd(a: PlanArgs) -> Result<()> {
    let mut s: plan::PlanSettings = config_or_default(&a.config)?;
    macro_rules! set { ($($f:ident),*) => { $( if a.$f.is_some() { s.$f = a.$f.clone(); } )* } }
    set!(
        noise,
        kappa,
        force,
        arm_start,
        arm_target,
        ankle_range,
        coarse,
        keep_linearisations,
        short_first,
        jacobians
    );
    if let Some(t) = a.task {
        s.task = t;
    }
    if let Some(p) = &a.policy {
        s.policy = p.clone();
    }
    if a.common.out.is_some() {
        s.out = a.common.out.clone();
    }
    s.check()?;
    let dir = OutDir::staged(s.out_dir())?;
    a.plan_on.only_on_balance(s.task == TaskKind::Balance)?;
    if s.task == TaskKind::Balance {
        let policy = if s.policy == "optimal" {
            balance::DEFAULT_POLICY.to_string()
        } else {
            s.policy.clone()
        };
        let task = s.balance_task()?;
        let (pmp, kappa) = balance::load_policy(&policy, &task)?;
        let model = balance::SharedModel::of(
            &BalanceSettings {
                model: a.plan_on.model.clone(),
                ..BalanceSettings::default()
            },
            &task,
        )?;
        let with = balance::load_parts(&a.plan_on.with, &task)?;
        let planner = s.planner(&task)?;
        let plan = balance::plan_with_planner(
            &pmp,
            s.kappa.unwrap_or(kappa),
            &with,
            &task,
            model.as_ref(),
            &planner,
        )?;
        let summary = balance::write_plan(&task, &plan, &planner, &dir)?;
        if !a.common.json {
            say(&plan_headline(&summary));
        }
        return finish(summary, &a.common, dir);
    }
    let (p, task, source) = plan::run(&s.policy, s.kappa, s.noise.unwrap_or(20.0))?;
    let summary = plan::write(&p, &task, &source, &dir)?;
    if !a.common.json {
        say(&plan_headline(&summary));
    }
    finish(summary, &a.common, dir)
}

/// What a plan came to, in one line of its summary's figures: its cost and sweeps,
/// whether the stopping rule was met, and on the robot its torques against their limits
/// and whether the controller keeps the robot up without noise.
fn plan_headline(s: &serde_json::Value) -> String {
    let f = |key: &str| s[key].as_f64().unwrap_or(f64::NAN);
    let short = |x: f64| {
        if x != 0.0 && !(1e-3..1e5).contains(&x.abs()) {
            format!("{x:.4e}")
        } else {
            format!("{x:.6}")
        }
    };
    let stop = if s["converged"] == true {
        "converged".to_string()
    } else {
        "NOT converged (stopped at the cap on sweeps or a stall)".to_string()
    };
    let sweeps = s["sweeps"].as_u64().unwrap_or(0);
    let mut line = format!(
        "planned: intrinsic cost {} in {sweeps} sweep{}, {stop}",
        short(f("intrinsic_cost")),
        if sweeps == 1 { "" } else { "s" }
    );
    if let Some(r) = s["largest_planned_torque_over_limit"].as_f64() {
        line += &format!("; largest planned torque {r:.3}x its limit");
    }
    let rollout = &s["noise_free_rollout"];
    if rollout["fallen"] == true {
        line += &format!("; the noise-free roll-out FALLS (t_s = {})", rollout["t_s"]);
    } else if rollout["fallen"] == false {
        line += "; the noise-free roll-out keeps balance";
    }
    if let Some(c) = s["expected_extrinsic_cost"].as_f64() {
        line += &format!("; expected extrinsic cost {}", short(c));
    }
    line
}

fn generalize_cmd(a: GeneralizeArgs) -> Result<()> {
    let balance_flags = a.arm_target.is_some() || a.arm_start.is_some();
    let task = task_of(a.task, &a.config)?;
    let balance = task == Some(TaskKind::Balance) || (task.is_none() && balance_flags);
    a.robot.only_on_balance(balance)?;
    if balance {
        let mut s: BalanceSettings = config_or_default(&a.config)?;
        macro_rules! set { ($($f:ident),*) => { $( if let Some(v) = a.$f.clone() { s.$f = v; } )* } }
        set!(
            method,
            policy,
            noise,
            arm_target,
            ankle_range,
            rollouts,
            seed,
            sine,
            jacobians
        );
        if let Some(v) = a.arm_start.clone() {
            s.arm_starts = v;
        }
        if a.start.is_some() || a.target.is_some() {
            anyhow::bail!(
                "--start and --target belong to the via-point task; the robot takes --arm-start and --arm-target"
            );
        }
        a.robot.apply(&mut s);
        if a.policy.is_none() && a.config.is_none() {
            s.policy = balance::default_policy(s.method).to_string();
        }
        let dir =
            OutDir::staged(a.common.out.clone().or(s.out.clone()).unwrap_or_else(|| {
                PathBuf::from(format!("results/generalize-balance-{}", s.method))
            }))?;
        let summary = balance::generalize(&s, &dir)?;
        return finish(summary, &a.common, dir);
    }
    if balance_flags
        || a.rollouts.is_some()
        || a.seed.is_some()
        || a.ankle_range.is_some()
        || a.sine.is_some()
        || a.jacobians.is_some()
    {
        anyhow::bail!(
            "--arm-target, --arm-start, --rollouts, --seed, --ankle-range, --sine and --jacobians belong to the balance task"
        );
    }
    let mut s: generalize::GeneralizeSettings = config_or_default(&a.config)?;
    macro_rules! set { ($($f:ident),*) => { $( if let Some(v) = a.$f { s.$f = v; } )* } }
    set!(task, method, policy, start, target, noise);
    if a.common.out.is_some() {
        s.out = a.common.out.clone();
    }
    let dir = OutDir::staged(s.out_dir())?;
    let (results, source, task) = generalize::run(&s)?;
    let summary = generalize::write(&s, &results, &source, &task, &dir)?;
    finish(summary, &a.common, dir)
}

fn reproduce_cmd(a: ReproduceArgs) -> Result<()> {
    if a.threads == Some(0) {
        anyhow::bail!("--threads must be at least 1");
    }
    let s = experiments::reproduce::ReproduceSettings {
        experiments: a.experiments,
        out: a.out.clone(),
        quick: a.quick,
        threads: a.threads,
        progress: std::io::stderr().is_terminal(),
        split: a.split.split()?,
    };
    use experiments::reproduce_balance::{balance_figure, balance_study};
    let (report, file) = match (a.task, a.figure) {
        (TaskKind::ViaPoint, Some(f)) => anyhow::bail!(
            "--figure {} is a figure of the balancing study: add --task balance",
            f.name()
        ),
        (TaskKind::ViaPoint, None) => (
            experiments::reproduce::via_point(&s)?,
            "REPORT.md".to_string(),
        ),
        (TaskKind::Balance, None) => (balance_study(&s, a.reuse)?, "REPORT-balance.md".to_string()),
        (TaskKind::Balance, Some(f)) => (
            balance_figure(&s, f, a.reuse)?,
            format!("REPORT-{}.md and {}", f.name(), f.file()),
        ),
    };
    if a.json {
        print_json(&report)?;
    } else if let Split::Shard(k) = s.split {
        say(&format!(
            "shard {k}: its runs of the study's trainings are in {}/*.shards/{}-of-{}",
            a.out.display(),
            k.index,
            k.count
        ));
    } else {
        say(&format!("wrote {} in {}", file, a.out.display()));
    }
    Ok(())
}

fn compose_cmd(a: ComposeArgs) -> Result<()> {
    use pmp::experiments::compose::{self, ComposeSettings};
    let mut s: ComposeSettings = config_or_default(&a.config)?;
    macro_rules! set { ($($f:ident),*) => { $( if let Some(v) = a.$f.clone() { s.$f = v; } )* } }
    set!(policy, arm_time, arm_precision, weight, rollouts, seed);
    if let Some(v) = a.arm_target.clone() {
        s.arm_targets = v;
    }
    if a.common.out.is_some() {
        s.out = a.common.out.clone();
    }
    let dir = OutDir::staged(
        s.out
            .clone()
            .unwrap_or_else(|| PathBuf::from("results/compose-balance")),
    )?;
    let r = compose::run(&s)?;
    let summary = compose::write(&r, &dir)?;
    finish(summary, &a.common, dir)
}

fn replan_cmd(a: ReplanArgs) -> Result<()> {
    use pmp::experiments::replan::{self, ReplanSettings};
    let mut s: ReplanSettings = config_or_default(&a.config)?;
    macro_rules! set { ($($f:ident),*) => { $( if let Some(v) = a.$f.clone() { s.$f = v; } )* } }
    set!(policy, dmp_policy, every, rollouts, seed);
    if a.common.out.is_some() {
        s.out = a.common.out.clone();
    }
    let dir = OutDir::staged(
        s.out
            .clone()
            .unwrap_or_else(|| PathBuf::from("results/replan-balance")),
    )?;
    let r = replan::run(&s)?;
    let summary = replan::write(&r, &dir)?;
    finish(summary, &a.common, dir)
}

fn model_cmd(a: ModelArgs) -> Result<()> {
    use pmp::experiments::model::{self, ModelCheckSettings};
    let mut s: ModelCheckSettings = config_or_default(&a.config)?;
    if let Some(seed) = a.seed {
        s.seed = seed;
    }
    let dir = OutDir::staged(
        a.common
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from("results/model-balance")),
    )?;
    let task = pmp::tasks::BalanceTask::default();
    let check = model::check(&task, &s)?;
    model::write_check(&check, &dir, &experiments::Provenance::new("model", s.seed))?;
    finish(&check, &a.common, dir)
}

fn compare_cmd(a: CompareArgs) -> Result<()> {
    use pmp::experiments::compare::{self, Input};
    let inputs: Vec<Input> = a
        .trainings
        .iter()
        .map(|t| match t.split_once('=') {
            Some((label, path)) if !label.is_empty() => Input {
                label: label.into(),
                path: path.into(),
            },
            _ => {
                let path = PathBuf::from(t);
                let name = path.file_name().map_or_else(
                    || t.clone(),
                    |n| {
                        n.to_string_lossy()
                            .trim_end_matches("_runs.csv")
                            .to_string()
                    },
                );
                Input { label: name, path }
            }
        })
        .collect();
    let c = compare::compare(&inputs, &a.budgets)?;
    let dir = OutDir::staged(
        a.common
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from("results/compare")),
    )?;
    compare::write(
        &c,
        &dir,
        a.title.as_deref(),
        // A comparison draws nothing at random: its seed is 0.
        &experiments::Provenance::new("compare", 0),
    )?;
    let path = dir.commit()?;
    if a.common.json {
        print_json(&c)
    } else {
        say_out(&compare::markdown(&c))?;
        say(&format!("wrote {}", path.display()));
        Ok(())
    }
}

fn simulate_cmd(a: SimulateArgs) -> Result<()> {
    use pmp::experiments::simulate::{self, SimulateSettings};
    use pmp::tasks::BalanceTask;
    let mut s: SimulateSettings = config_or_default(&a.config)?;
    macro_rules! set { ($($f:ident),*) => { $( if let Some(v) = a.$f.clone() { s.$f = v; } )* } }
    set!(task, force, arm_start, controls);
    if a.common.out.is_some() {
        s.out = a.common.out.clone();
    }
    if s.task != TaskKind::Balance {
        anyhow::bail!(
            "simulate replays torques on the balance task, not '{}'",
            s.task
        );
    }
    let task = BalanceTask {
        arm_start: s.arm_start,
        force: s.force,
        ..BalanceTask::default()
    };
    task.validate().map_err(anyhow::Error::msg)?;
    let torques = match s.controls.as_str() {
        "zero" => None,
        f => Some(simulate::read_torques(
            std::path::Path::new(f),
            task.horizon - 1,
        )?),
    };
    let dir = OutDir::staged(
        s.out
            .clone()
            .unwrap_or_else(|| PathBuf::from("results/simulate-balance")),
    )?;
    let r = simulate::run(&task, torques.as_deref())?;
    let summary = simulate::write(&task, &r, &s.controls, &dir)?;
    finish(summary, &a.common, dir)
}

/// An error that names a flag the user did not give, whose key the config file sets,
/// names that key and file instead (`noise` in experiments/x.toml, not `--noise`); a
/// command quoted in backticks is left as it is.
fn from_config(text: &str) -> String {
    let args: Vec<String> = std::env::args().collect();
    let config = args
        .iter()
        .position(|a| a == "--config")
        .and_then(|i| args.get(i + 1).cloned())
        .or_else(|| {
            args.iter()
                .find_map(|a| a.strip_prefix("--config=").map(str::to_string))
        });
    let Some(config) = config else {
        return text.to_string();
    };
    let keys: Vec<String> = experiments::read_text(
        std::path::Path::new(&config),
        experiments::MAX_SETTINGS_FILE,
        "config file",
    )
    .ok()
    .and_then(|t| t.parse::<toml::Table>().ok())
    .map(|t| t.keys().cloned().collect())
    .unwrap_or_default();
    let given = |flag: &str| {
        args.iter()
            .any(|a| a == flag || a.starts_with(&format!("{flag}=")))
    };
    let mut out = String::new();
    let mut quoted = false;
    let mut rest = text;
    while let Some(i) = rest.find(['`', '-']) {
        out.push_str(&rest[..i]);
        rest = &rest[i..];
        if rest.starts_with('`') {
            quoted = !quoted;
            out.push('`');
            rest = &rest[1..];
            continue;
        }
        if !rest.starts_with("--") {
            out.push('-');
            rest = &rest[1..];
            continue;
        }
        let tail = &rest[2..];
        let len = tail
            .find(|c: char| !(c.is_ascii_lowercase() || c == '-'))
            .unwrap_or(tail.len());
        let (flag, key) = (&rest[..2 + len], tail[..len].replace('-', "_"));
        if len > 0 && !quoted && !given(flag) && keys.contains(&key) {
            out.push_str(&format!("`{key}` in {config}"));
        } else {
            out.push_str(flag);
        }
        rest = &rest[2 + len..];
    }
    out.push_str(rest);
    out
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(
                e.kind(),
                ErrorKind::DisplayHelp
                    | ErrorKind::DisplayVersion
                    | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
            ) {
                let _ = e.print();
                return if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
                    ExitCode::from(2)
                } else {
                    ExitCode::SUCCESS
                };
            }
            // One line: clap's first, which names the flag and the value.
            let text = e.to_string();
            say(text.lines().next().unwrap_or("error: bad arguments"));
            return ExitCode::from(2);
        }
    };
    if let Err(e) = pmp::output::watch_interrupts() {
        say(&format!("warning: {e:#}"));
    }
    let result = match cli.command {
        Command::Train(a) => train_cmd(a),
        Command::Evaluate(a) => evaluate_cmd(a),
        Command::Plan(a) => plan_cmd(a),
        Command::Generalize(a) => generalize_cmd(a),
        Command::Reproduce(a) => reproduce_cmd(a),
        Command::Simulate(a) => simulate_cmd(a),
        Command::Model(a) => model_cmd(a),
        Command::Compare(a) => compare_cmd(a),
        Command::Compose(a) => compose_cmd(a),
        Command::Replan(a) => replan_cmd(a),
        Command::Slurm(a) => slurm_cmd(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let text = format!("{e:#}").replace('\n', " ");
            say(&format!("error: {}", from_config(&text)));
            ExitCode::FAILURE
        }
    }
}
