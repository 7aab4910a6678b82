//! The PMP of the balancing task (paper section 4.2, appendix B.2, Table A5): N phases
//! (the paper's N = 2), the last ending at T at the upright rest state (fixed).
//!
//! `θ = [d^[1], g^[1] (4 angles, 4 velocities), …, d^[N-1], g^[N-1], r^[1] (8), h^[1] (4),
//! …, r^[N], h^[N]]`: `21 N - 9` numbers, 33 for N = 2 (the paper's 32 and the via-point
//! time). `d^[i]` is phase i's duration, in [0.1, 4.6 / (N - 1)] s (our choice where the
//! paper has one via-point: its time in [0.1, 4.6]; the bound keeps the via-points in order
//! and before T). Angles of `g^[i]` are bounded by the valid joint ranges, its velocities by
//! ±5 rad/s (our choice: the push gives at most about 2 rad/s); r and h are log10
//! precisions with the bounds of Table A5.

use super::{Primitive, RunMemory, Table};
use crate::dynamics::lwr::{LearnedRobot, LwrSettings, RobotLwr};
use crate::dynamics::{Controller, Dynamics};
use crate::planner::aico::Aico;
use crate::planner::{
    self, AicoSettings, ControlLimited, Phase, PhaseBoundary, Plan, PlanError, StateLimited,
    ViaPointCost,
};
use crate::search::ParamSpace;
use crate::tasks::balance::{BalanceTask, JOINTS, State, Torques};
use crate::tasks::{Rollout, Task};
use nalgebra::{DVector, SVector, Vector4};
use serde::{Deserialize, Serialize};

/// The planner's first linearisation trajectory.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InitialGuess {
    /// The straight line through the start state and the via-points (paper section 3.5),
    /// velocities included.
    StraightLine,
    /// The start posture held at rest over the horizon, with the torques that hold it
    /// against gravity (zero for the upright robot; without them the first sweep diverged
    /// for every arm start but 0 in Figure 11), see [`held_start`]: the first sweep is
    /// then an LQR about the start posture, and the roll-out line search (see
    /// `LinearisationPoint::Rollout`) takes it from there. On this robot the straight line
    /// interpolates the via-point's velocities over hundreds of steps, and linearising on
    /// it diverges for most new arm targets (measured with a learned policy: the held
    /// start plans every arm target of Figure 10, the straight line fails at 1, 2, 2.5).
    HeldStart,
}

/// A balancing PMP's parameters, in the order of [`BalancePmp::names`]; their number
/// gives the number of phases ([`BalancePmp::dim`]).
#[derive(Clone, Debug, PartialEq)]
pub struct BalancePmp {
    /// The `21 N - 9` parameters.
    pub theta: Vec<f64>,
}

/// The bound on the via-point's joint velocities (rad/s).
pub const VIA_VELOCITY_BOUND: f64 = 5.0;

/// The most phases a balancing PMP may have.
pub const MAX_PHASES: usize = 10;

impl BalancePmp {
    /// The number of parameters of the paper's PMP (N = 2).
    pub const DIM: usize = Self::dim(2);

    /// The number of parameters with `phases` phases: a duration and a via-point (8) for
    /// each of the N - 1 free via-points, precisions (8) and control costs (4) for each phase.
    pub const fn dim(phases: usize) -> usize {
        21 * phases - 9
    }

    /// The number of phases N.
    pub fn phases(&self) -> usize {
        (self.theta.len() + 9) / 21
    }

    /// Where the precisions of phase `i` (0-based) start in θ.
    fn precision_offset(phases: usize, i: usize) -> usize {
        9 * (phases - 1) + 12 * i
    }

    /// Parameter names of the paper's PMP (N = 2).
    pub fn names() -> Vec<String> {
        Self::names_n(2)
    }

    /// Parameter names with `phases` phases.
    pub fn names_n(phases: usize) -> Vec<String> {
        let mut n = vec![];
        for i in 1..phases {
            n.push(format!("d{i}"));
            n.extend(JOINTS.iter().map(|j| format!("g{i}_{j}")));
            n.extend(JOINTS.iter().map(|j| format!("g{i}_{j}_vel")));
        }
        for phase in 1..=phases {
            n.extend(JOINTS.iter().map(|j| format!("log10_r{phase}_{j}")));
            n.extend(JOINTS.iter().map(|j| format!("log10_r{phase}_{j}_vel")));
            n.extend(JOINTS.iter().map(|j| format!("log10_h{phase}_{j}")));
        }
        n
    }

    /// The number of phases of a policy with these parameter names (one more than its
    /// via-point durations `d1`, `d2`, …).
    pub fn phases_of<'a>(names: impl IntoIterator<Item = &'a String>) -> usize {
        1 + names
            .into_iter()
            .filter(|n| {
                n.strip_prefix('d')
                    .is_some_and(|r| !r.is_empty() && r.chars().all(|c| c.is_ascii_digit()))
            })
            .count()
    }

    /// The search box of the paper's PMP (N = 2).
    pub fn space(task: &BalanceTask) -> ParamSpace {
        Self::space_n(task, 2)
    }

    /// The search box with `phases` phases (Table A5, the task's valid ranges for the
    /// via-points' angles).
    pub fn space_n(task: &BalanceTask, phases: usize) -> ParamSpace {
        let names = Self::names_n(phases);
        let refs: Vec<&str> = names.iter().map(|s| s.as_str()).collect();
        let (mut lo, mut hi) = (vec![], vec![]);
        for _ in 1..phases {
            lo.push(0.1);
            hi.push(4.6 / (phases - 1) as f64);
            for v in &task.valid {
                lo.push(v[0]);
                hi.push(v[1]);
            }
            lo.extend([-VIA_VELOCITY_BOUND; 4]);
            hi.extend([VIA_VELOCITY_BOUND; 4]);
        }
        for _ in 0..phases {
            lo.extend([-2.0; 4]);
            hi.extend([4.0; 4]);
            lo.extend([-4.0; 4]);
            hi.extend([2.0; 4]);
            lo.extend([-9.0; 4]);
            hi.extend([-3.0; 4]);
        }
        ParamSpace::new(&refs, &lo, &hi)
    }

    /// Before learning (N = 2): see [`BalancePmp::initial_n`].
    pub fn initial(task: &BalanceTask) -> Self {
        Self::initial_n(task, 2)
    }

    /// Before learning: every via-point is the start state (paper section 3.5), every
    /// other parameter at the centre of its range.
    pub fn initial_n(task: &BalanceTask, phases: usize) -> Self {
        let mut theta = Self::space_n(task, phases).centre();
        let x1 = task.start_state();
        for i in 0..phases - 1 {
            for j in 0..8 {
                theta[9 * i + 1 + j] = x1[j].clamp(-VIA_VELOCITY_BOUND, VIA_VELOCITY_BOUND);
            }
        }
        Self { theta }
    }

    /// A hand-set example (a fixture for tests and benchmarks, not a learned policy): a
    /// via-point at 1 s that barely matters, the upright state at the end with precisions
    /// 1e4 (angles) and 1e2 (velocities), control costs 1e-6.
    pub fn upright_example(task: &BalanceTask) -> Self {
        let mut th = Self::initial(task).theta;
        th[0] = 1.0;
        for j in 0..4 {
            th[9 + j] = -2.0;
            th[13 + j] = -4.0;
            th[17 + j] = -6.0;
            th[21 + j] = 4.0;
            th[25 + j] = 2.0;
            th[29 + j] = -6.0;
        }
        Self { theta: th }
    }

    /// A hand-set primitive that asks only for the arm at `angle` at `time` (s): a
    /// via-point with precision `10^log10_precision` on the arm's angle and the least the
    /// box allows (1e-2, 1e-4 on velocities) elsewhere, the same least precisions at T and
    /// the least control costs (1e-9). Alone it keeps nothing balanced; it is meant to be
    /// added to another PMP's cost ([`plan_sum_on`]).
    pub fn arm_via_point(task: &BalanceTask, time: f64, angle: f64, log10_precision: f64) -> Self {
        let mut th = Self::initial(task).theta;
        th[0] = time;
        for j in 0..8 {
            th[1 + j] = 0.0;
        }
        th[1] = angle;
        for phase in 0..2 {
            let r = Self::precision_offset(2, phase);
            for j in 0..4 {
                th[r + j] = -2.0;
                th[r + 4 + j] = -4.0;
                th[r + 8 + j] = -9.0;
            }
        }
        th[Self::precision_offset(2, 0)] = log10_precision;
        Self { theta: th }
    }

    /// The intrinsic cost for `task`, with within-phase state weight `kappa` (eq. 3):
    /// phase i ends at the sum of the first i durations, the last at T.
    pub fn cost(&self, task: &BalanceTask, kappa: f64) -> ViaPointCost<8, 4> {
        let t = &self.theta;
        let n = self.phases();
        let last = (task.horizon - 1) as f64;
        let mut time = 0.0;
        let mut phases = Vec::with_capacity(n);
        for i in 0..n {
            let r = Self::precision_offset(n, i);
            let (end, target) = if i + 1 < n {
                time += t[9 * i];
                (
                    (time / task.dt).clamp(1.0, last - 1.0),
                    SVector::<f64, 8>::from_fn(|j, _| t[9 * i + 1 + j]),
                )
            } else {
                (last, task.rest_state())
            };
            phases.push(Phase::from_log10(
                end,
                target,
                &t[r..r + 8],
                &t[r + 8..r + 12],
            ));
        }
        // Rounded, not blended as on the via-point task: every balancing result so far
        // was made with it (README, via-point findings: "The PMP's cost jumped in `d`").
        ViaPointCost {
            phases,
            kappa,
            boundary: PhaseBoundary::Rounded,
        }
    }

    /// Parameters to controller: AICO with torque limits on the task's planning model.
    pub fn plan(
        &self,
        task: &BalanceTask,
        kappa: f64,
        limits: TorqueLimits,
        settings: &AicoSettings,
    ) -> Result<Plan<8, 4>, PlanError> {
        self.plan_from(task, kappa, limits, settings, InitialGuess::HeldStart)
    }

    /// [`BalancePmp::plan`] on another model of the robot (a learned one, PMP-M).
    pub fn plan_on<D: Dynamics<8, 4>>(
        &self,
        model: &D,
        task: &BalanceTask,
        kappa: f64,
        limits: TorqueLimits,
        settings: &AicoSettings,
    ) -> Result<Plan<8, 4>, PlanError> {
        let (init, controls) = held_start(task);
        let inner = self.cost(task, kappa);
        plan_constrained_on(
            model, task, inner, limits, settings, &init, &controls, false,
        )
    }

    /// [`BalancePmp::plan`] from a chosen first linearisation trajectory.
    pub fn plan_from(
        &self,
        task: &BalanceTask,
        kappa: f64,
        limits: TorqueLimits,
        settings: &AicoSettings,
        guess: InitialGuess,
    ) -> Result<Plan<8, 4>, PlanError> {
        let inner = self.cost(task, kappa);
        let x1 = task.start_state();
        let (init, controls) = match guess {
            InitialGuess::StraightLine => (
                inner.straight_line(&x1),
                vec![Vector4::zeros(); task.horizon - 1],
            ),
            InitialGuess::HeldStart => held_start(task),
        };
        plan_constrained(task, inner, limits, settings, &init, &controls, false)
    }
}

/// One term of a composed plan: a PMP with its κ and weight.
#[derive(Clone, Debug, PartialEq)]
pub struct Weighted {
    /// The weight of its intrinsic cost (≥ 0).
    pub weight: f64,
    /// The PMP.
    pub pmp: BalancePmp,
    /// Its within-phase weight κ.
    pub kappa: f64,
}

/// The plan of several PMPs' intrinsic costs summed with their weights (paper section 5:
/// new movements from a linear combination of cost functions), on `model`, from the
/// held start.
pub fn plan_sum_on<D: Dynamics<8, 4>>(
    model: &D,
    parts: &[Weighted],
    task: &BalanceTask,
    limits: TorqueLimits,
    settings: &AicoSettings,
) -> Result<Plan<8, 4>, PlanError> {
    let cost = planner::CostSum {
        terms: parts
            .iter()
            .map(|p| (p.weight, p.pmp.cost(task, p.kappa)))
            .collect(),
    };
    let (init, controls) = held_start(task);
    plan_constrained_on(model, task, cost, limits, settings, &init, &controls, false)
}

/// The PMP's controller re-planned from the measured state every `every` control steps
/// (issue 12): the rest of the horizon is planned again with the same intrinsic cost (the
/// via-points keep their times, [`planner::Shifted`]), warm-started from the rest of the
/// last plan, with the hard torque limits. `every >= T - 1` never re-plans: it is the
/// plan-once controller. Roll-outs must run one after another (the state restarts at
/// step 0).
pub struct Replanning<C> {
    task: BalanceTask,
    cost: C,
    limits: TorqueLimits,
    settings: AicoSettings,
    every: usize,
    first: Plan<8, 4>,
    state: std::sync::Mutex<ReplanState>,
    /// Warm-start each re-plan from the rest of the last plan (`false`: cold, from the
    /// measured posture held still, as the first plan starts).
    pub warm: bool,
    /// The model the re-plans plan on (`None`: the task's analytic model).
    model: Option<std::sync::Arc<dyn Dynamics<8, 4> + Send>>,
}

/// The plan in force, the step it starts at, and the re-planning statistics.
struct ReplanState {
    start: usize,
    plan: Plan<8, 4>,
    replans: usize,
    failed: usize,
    seconds: f64,
    sweeps: usize,
}

/// How often and how fast a [`Replanning`] controller re-planned.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReplanStats {
    /// Re-plans made.
    pub replans: usize,
    /// Their planner sweeps, in all.
    pub sweeps: usize,
    /// Re-plans that failed (the last plan was kept).
    pub failed: usize,
    /// Their mean wall time (s).
    pub mean_seconds: f64,
}

/// Re-plans go straight to the hard limits from the last plan (`true`), or through the
/// soft stage first as a plan from the start does (`false`).
const REPLAN_HARD_ONLY: bool = false;

/// Re-plans stop this many steps before the horizon's end (too short to matter).
const REPLAN_TAIL: usize = 10;

impl<C: crate::planner::StageCost<8, 4> + Clone + Sync + Send> Replanning<C> {
    /// The controller of `first` (the plan of `cost` from the task's start), re-planned
    /// every `every` steps.
    pub fn new(
        task: &BalanceTask,
        cost: C,
        limits: TorqueLimits,
        settings: &AicoSettings,
        every: usize,
        first: Plan<8, 4>,
    ) -> Self {
        let settings = AicoSettings {
            covariance: false,
            ..settings.clone()
        };
        Self {
            task: task.clone(),
            cost,
            limits,
            settings,
            every: every.max(1),
            state: std::sync::Mutex::new(ReplanState {
                start: 0,
                plan: first.clone(),
                replans: 0,
                failed: 0,
                seconds: 0.0,
                sweeps: 0,
            }),
            first,
            warm: true,
            model: None,
        }
    }

    /// The same controller re-planning on `model` (a learned one, PMP-M's) instead of the
    /// task's analytic model.
    pub fn on_model(self, model: std::sync::Arc<dyn Dynamics<8, 4> + Send>) -> Self {
        Self {
            model: Some(model),
            ..self
        }
    }

    /// How often and how fast it re-planned, over every roll-out so far.
    pub fn stats(&self) -> ReplanStats {
        let st = self.state.lock().unwrap_or_else(|e| e.into_inner());
        let made = st.replans + st.failed;
        ReplanStats {
            replans: st.replans,
            sweeps: st.sweeps,
            failed: st.failed,
            mean_seconds: if made > 0 {
                st.seconds / made as f64
            } else {
                0.0
            },
        }
    }

    /// The plan of the rest of the horizon from `x` at step `k`, from the rest of `last`
    /// (which starts at step `start`).
    fn replan(
        &self,
        k: usize,
        x: &State,
        start: usize,
        last: &Plan<8, 4>,
    ) -> Result<Plan<8, 4>, PlanError> {
        let from = k - start;
        let (init, controls) = if self.warm {
            let mut init: Vec<State> = last.mean[from..].to_vec();
            init[0] = *x;
            (init, last.controls[from..].to_vec())
        } else {
            held_from(&self.task, x, last.mean.len() - from)
        };
        let cost = planner::Shifted {
            inner: self.cost.clone(),
            offset: k,
        };
        let analytic;
        let model: &dyn Dynamics<8, 4> = match &self.model {
            Some(m) => &**m,
            None => {
                analytic = self.task.planning_model();
                &analytic
            }
        };
        plan_constrained_on(
            model,
            &self.task,
            cost,
            self.limits,
            &self.settings,
            &init,
            &controls,
            REPLAN_HARD_ONLY,
        )
    }
}

impl<C: crate::planner::StageCost<8, 4> + Clone + Sync + Send> Controller<8, 4> for Replanning<C> {
    fn control(&self, k: usize, x: &State) -> Torques {
        let mut st = self.state.lock().unwrap_or_else(|e| e.into_inner());
        if k == 0 {
            st.start = 0;
            st.plan = self.first.clone();
        } else if k.is_multiple_of(self.every)
            && k + REPLAN_TAIL < self.task.horizon
            && k != st.start
        {
            let started = std::time::Instant::now();
            match self.replan(k, x, st.start, &st.plan) {
                Ok(p)
                    if p.controller
                        .gains
                        .iter()
                        .all(|g| g.iter().all(|v| v.is_finite())) =>
                {
                    st.sweeps += p.sweeps;
                    st.plan = p;
                    st.start = k;
                    st.replans += 1;
                }
                _ => st.failed += 1,
            }
            st.seconds += started.elapsed().as_secs_f64();
        }
        let start = st.start;
        st.plan.controller.control(k - start, x)
    }
}

/// How the balancing planner keeps the torque limits (`shared/spec/algorithms.md`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TorqueLimits {
    /// Hard bounds: a box-constrained backward pass (Box-DDP); planned torques never
    /// exceed a limit.
    Hard,
    /// A stiff quadratic pull `k (|u_i| − L_i)²` on torques beyond their limits (the
    /// known constraint cost `c_p` of paper eq. 2), stiffness `k`.
    Soft(f64),
}

/// Plans `inner` plus the task's known constraints (see [`constrained`]) on the task's
/// planning model from the linearisation point `(init, controls)`. With hard limits from
/// a point the model cannot follow (the held start), the plan first solves the soft-limit
/// problem to a relative expected decrease of 1e-4 and then the hard one from there: the
/// box-constrained pass from the held start feeds back none of the torques that start at
/// a limit, and the robot falls in its first roll-out. A `warm` start, the plan of a
/// nearby parameter vector, goes to the hard problem at once.
pub fn plan_constrained<C: crate::planner::StageCost<8, 4> + Clone>(
    task: &BalanceTask,
    inner: C,
    limits: TorqueLimits,
    settings: &AicoSettings,
    init: &[State],
    controls: &[Torques],
    warm: bool,
) -> Result<Plan<8, 4>, PlanError> {
    let model = task.planning_model();
    plan_constrained_on(&model, task, inner, limits, settings, init, controls, warm)
}

/// [`plan_constrained`] on `model` instead of the task's planning model.
#[allow(clippy::too_many_arguments)]
pub fn plan_constrained_on<D, C>(
    model: &D,
    task: &BalanceTask,
    inner: C,
    limits: TorqueLimits,
    settings: &AicoSettings,
    init: &[State],
    controls: &[Torques],
    warm: bool,
) -> Result<Plan<8, 4>, PlanError>
where
    D: Dynamics<8, 4> + ?Sized,
    C: crate::planner::StageCost<8, 4> + Clone,
{
    // The horizon is the first guess's: the task's, or what is left of it when re-planning.
    let horizon = init.len();
    let TorqueLimits::Hard = limits else {
        let cost = constrained(task, inner, limits);
        return Aico::new(horizon, settings.clone())?.solve(model, &cost, init, controls);
    };
    let l = Torques::from(task.torque_limits);
    let hard = |init: &[State], controls: &[Torques]| {
        let cost = constrained(task, inner.clone(), limits);
        Aico::new(horizon, settings.clone())?
            .with_control_bounds(-l, l)?
            .solve(model, &cost, init, controls)
    };
    if warm {
        return hard(init, controls);
    }
    let n = settings.short_first;
    if n >= 2
        && n < horizon
        && let Some((xs, us, short_sweeps)) =
            short_guess(model, task, &inner, settings, init, controls)
    {
        // Coarse to fine is for the held start; from the short plan's guess it only costs.
        let rest = AicoSettings {
            short_first: 0,
            coarse: 1,
            ..settings.clone()
        };
        let from_short =
            plan_constrained_on(model, task, inner.clone(), limits, &rest, &xs, &us, false);
        if let Ok(mut plan) = from_short {
            plan.sweeps += short_sweeps;
            if plan.converged {
                return Ok(plan);
            }
            // Never worse than without: the plan from the given guess too, the cheaper kept.
            return Ok(
                match plan_constrained_on(model, task, inner, limits, &rest, init, controls, false)
                {
                    Ok(mut cold) if cold.cost < plan.cost => {
                        cold.sweeps += plan.sweeps;
                        cold
                    }
                    Ok(cold) => {
                        plan.sweeps += cold.sweeps;
                        plan
                    }
                    Err(_) => plan,
                },
            );
        }
    }
    if settings.coarse > 1
        && let Some(plan) = coarse_first(model, task, &inner, settings, init, controls, &hard)
    {
        return Ok(plan);
    }
    // The soft stage, then the hard one from its plan, on one solver: the model's
    // linearisation where the soft stage ended is the hard stage's first.
    let soft_settings = first_stage(settings);
    let mut solver = Aico::new(horizon, soft_settings)?;
    let soft = solver.solve(model, &soft_limited(task, inner.clone()), init, controls)?;
    let cost = constrained(task, inner, limits);
    let mut plan = solver.resolve(settings.clone(), Some((-l, l)), model, &cost)?;
    plan.sweeps += soft.sweeps;
    Ok(plan)
}

/// `inner` with the torque limits as the soft penalty: the problem of a plan's first
/// stage, which must find a movement within the limits from a start the model cannot
/// follow (see [`plan_constrained`]).
fn soft_limited<C>(task: &BalanceTask, inner: C) -> Constrained<C> {
    constrained(
        task,
        inner,
        TorqueLimits::Soft(BalancePmpPrimitive::STIFFNESS),
    )
}

/// A first stage's planner: `settings` stopping at a relative expected decrease of 1e-4,
/// without covariances (the next stage refines it).
fn first_stage(settings: &AicoSettings) -> AicoSettings {
    AicoSettings {
        stop: 1e-4,
        covariance: false,
        ..settings.clone()
    }
}

/// [`AicoSettings::short_first`]'s first guess: the soft-limit problem over the first
/// `n` states ([`crate::planner::Truncated`]: the last pays the final cost) from the
/// guess's first `n`, its plan then held still to the horizon's end ([`held_from`]), with
/// the sweeps it took. `None` when that plan fails.
fn short_guess<D, C>(
    model: &D,
    task: &BalanceTask,
    inner: &C,
    settings: &AicoSettings,
    init: &[State],
    controls: &[Torques],
) -> Option<(Vec<State>, Vec<Torques>, usize)>
where
    D: Dynamics<8, 4> + ?Sized,
    C: crate::planner::StageCost<8, 4> + Clone,
{
    let n = settings.short_first;
    let cost = crate::planner::Truncated {
        inner: soft_limited(task, inner.clone()),
        last: controls.len(),
    };
    let short_settings = first_stage(settings);
    let plan = Aico::new(n, short_settings)
        .ok()?
        .solve(model, &cost, &init[..n], &controls[..n - 1])
        .ok()?;
    let (tail_x, tail_u) = held_from(task, &plan.mean[n - 1], init.len() - n + 1);
    let mut xs = plan.mean;
    xs.extend_from_slice(&tail_x[1..]);
    let mut us = plan.controls;
    us.extend_from_slice(&tail_u);
    Some((xs, us, plan.sweeps))
}

/// The fine stage [`coarse_first`] hands its refined guess to.
type HardStage<'a> = dyn Fn(&[State], &[Torques]) -> Result<Plan<8, 4>, PlanError> + 'a;

/// The soft-limit problem on the grid of [`AicoSettings::coarse`] from the guess taken at
/// every `f`-th step, its controller rolled out on the fine model (torques clamped to the
/// limits), and the hard problem from there. `None` when the model has no coarse form,
/// either stage fails or the hard stage does not converge: the caller then plans on the
/// fine grid alone, so the option never returns a worse plan than without it.
fn coarse_first<D, C>(
    model: &D,
    task: &BalanceTask,
    inner: &C,
    settings: &AicoSettings,
    init: &[State],
    controls: &[Torques],
    hard: &HardStage<'_>,
) -> Option<Plan<8, 4>>
where
    D: Dynamics<8, 4> + ?Sized,
    C: crate::planner::StageCost<8, 4> + Clone,
{
    let f = settings.coarse;
    let coarse_model = model.coarsened(f)?;
    let cost = crate::planner::Coarsened {
        inner: soft_limited(task, inner.clone()),
        factor: f,
        fine_steps: controls.len(),
    };
    let n = cost.horizon();
    let ci: Vec<State> = (0..n).map(|j| init[(f * j).min(init.len() - 1)]).collect();
    let cu: Vec<Torques> = (0..n - 1)
        .map(|j| controls[(f * j).min(controls.len() - 1)])
        .collect();
    let coarse_settings = first_stage(settings);
    let plan = Aico::new(n, coarse_settings)
        .ok()?
        .solve(&*coarse_model, &cost, &ci, &cu)
        .ok()?;
    let l = Torques::from(task.torque_limits);
    let mut xs = vec![State::zeros(); init.len()];
    let mut us = vec![Torques::zeros(); controls.len()];
    crate::planner::refine(
        model,
        &init[0],
        f,
        &plan.mean,
        &plan.controls,
        &plan.controller,
        |u| u.zip_zip_map(&-l, &l, |v, lo, hi| v.clamp(lo, hi)),
        &mut xs,
        &mut us,
    );
    let mut fine = hard(&xs, &us).ok()?;
    fine.sweeps += plan.sweeps;
    fine.converged.then_some(fine)
}

/// The sweeps a warm start may take before the plan starts cold instead: a warm start
/// that has not converged is dropped (far from the plan it starts from, it ends in a
/// costlier local optimum). Off by default; README, "Speed", has the measurements.
pub const WARM_SWEEPS: usize = 15;

/// How many of a learning run's recent plans are kept as warm starts.
pub const WARM_LIBRARY: usize = 16;

/// A plan starts warm only from a kept plan whose parameters lie within this Euclidean
/// distance in the unit box of the free parameters (0.02 of every range moved, 33
/// parameters: 0.115); farther, it starts cold at once.
pub const WARM_DISTANCE: f64 = 0.12;

/// A learning run's recent plans, by their parameters in the unit box: the warm starts
/// of its next episodes (the nearest one within [`WARM_DISTANCE`]).
#[derive(Default)]
struct WarmStarts {
    plans: std::collections::VecDeque<(DVector<f64>, Vec<State>, Vec<Torques>)>,
}

impl WarmStarts {
    fn nearest(&self, z: &DVector<f64>) -> Option<(&[State], &[Torques])> {
        self.plans
            .iter()
            .map(|(y, m, c)| ((y - z).norm(), m, c))
            .filter(|(d, _, _)| *d <= WARM_DISTANCE)
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, m, c)| (m.as_slice(), c.as_slice()))
    }

    fn keep(&mut self, z: DVector<f64>, plan: &Plan<8, 4>) {
        if self.plans.len() == WARM_LIBRARY {
            self.plans.pop_back();
        }
        self.plans
            .push_front((z, plan.mean.clone(), plan.controls.clone()));
    }
}

/// The balancing PMP as a primitive: AICO with the torque limits on the task's planning model, within-phase state weight `kappa`, and,
/// with `fixed_via_velocities`, the first via-point's velocities fixed at 0 (29 learned
/// parameters instead of 33; `shared/spec/balance.md` asks which works better).
#[derive(Clone, Debug)]
pub struct BalancePmpPrimitive {
    /// κ.
    pub kappa: f64,
    /// How the planner keeps the torque limits.
    pub torque_limits: TorqueLimits,
    /// The planner's settings.
    pub aico: AicoSettings,
    /// The number of phases N (the paper's 2).
    pub phases: usize,
    /// Fix the via-points' velocities at 0.
    pub fixed_via_velocities: bool,
    /// In a learning run, start each plan from the nearest of the run's recent plans
    /// ([`WARM_DISTANCE`], [`WARM_LIBRARY`]; off by default:
    /// see [`WARM_SWEEPS`]).
    pub warm_start: bool,
    /// Re-plan from the measured state every this many steps ([`Replanning`]; `None`:
    /// plan once), in learning as in evaluation.
    pub replan_every: Option<usize>,
    /// PMP-M (paper section 3.3): each learning run learns its own model of the robot and
    /// plans on it; `None` plans on the analytic model.
    pub model_learning: Option<ModelLearning>,
    /// A learned model to plan with outside a learning run (`None`: the analytic one).
    pub model: Option<std::sync::Arc<LearnedRobot>>,
    /// The trust region of the run that learned `model`, if it had one: plans of a task
    /// that starts where its reference starts use it.
    pub trust: Option<std::sync::Arc<TrustRegion>>,
}

/// How a PMP-M run learns its model and plans on it. The default is the loop measured to
/// learn to balance best (README, "PMP-M"): 10 demonstrations, plans inside a trust region
/// on the states of the run's best roll-out, 64 neighbours and a ridge of 1e-6; the trust
/// region on its torques instead is `imitation = 0.01`, `tracking = [0, 0]`
/// (`experiments/balance_train_pmp_m_imitation.toml`); the paper's loop is
/// `demonstrations = 0`, `tracking = [0, 0]`, `plan_from = "held"`
/// (`experiments/balance_train_pmp_m.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelLearning {
    /// The regression.
    pub lwr: LwrSettings,
    /// Which torques enter the data.
    pub torques: TorqueSignal,
    /// Roll-outs of a joint-space PD controller before the first episode, whose data start
    /// the buffer (0: the first plan is made on the empty model).
    pub babbling_rollouts: usize,
    /// Roll-outs of a recovery that balances (the hand-set upright PMP planned on the
    /// analytic model, standing in for a teacher's demonstrations) added to the buffer
    /// before the first episode (default 10; 0 shows none). Beyond the paper, which does
    /// not say how its buffer starts.
    pub demonstrations: usize,
    /// `λ_u` of [`planner::Imitating`]: each planned torque pays `λ_u ‖u_k − ū_k‖²` for
    /// leaving the torques of the plan's first guess ([`ModelLearning::plan_from`];
    /// default 0, as in the paper: none). Beyond the paper.
    pub imitation: f64,
    /// `[w_q, w_q̇]` of [`planner::Tracking`]: each planned state pays `w_q` per squared
    /// radian of its angles and `w_q̇` per squared rad/s of its velocities for leaving the
    /// reference roll-out's states (default `[1e3, 1e1]`; `[0, 0]`: none). A trust region
    /// on where the model has data instead of on the torques (README, "PMP-M"). Beyond
    /// the paper.
    pub tracking: [f64; 2],
    /// How many of the latest episodes the reference is chosen from: their cheapest
    /// roll-out, so that the trust region's centre moves with the search (0, the default:
    /// the cheapest of the whole run, which a lucky roll-out can hold for good; README,
    /// "PMP-M"). Beyond the paper.
    pub reference_window: usize,
    /// Where each plan's first linearisation lies: the run's best roll-out so far (the
    /// default), or the held start, as on the analytic model and in the paper's loop.
    pub plan_from: PlanFrom,
}

impl Default for ModelLearning {
    fn default() -> Self {
        Self {
            lwr: LwrSettings {
                neighbours: 64,
                ridge: 1e-6,
                ..LwrSettings::default()
            },
            torques: TorqueSignal::Measured,
            babbling_rollouts: 10,
            demonstrations: 10,
            imitation: 0.0,
            tracking: [1e3, 1e1],
            reference_window: 0,
            plan_from: PlanFrom::BestRollout,
        }
    }
}

/// The first linearisation of a PMP-M plan.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PlanFrom {
    /// [`held_start`].
    Held,
    /// The executed roll-out of lowest extrinsic cost among the run's babbling,
    /// demonstrations and episodes so far, or among its last
    /// [`ModelLearning::reference_window`] episodes (its states and commanded torques; a
    /// fallen one continued as [`held_from`] its last state): where the model has data.
    BestRollout,
}

/// Which torque a PMP-M run's data record (README, "PMP-M", has the measurements).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TorqueSignal {
    /// The torque the joints' torque sensors measure: the command plus the torque noise,
    /// clipped by the motors (the task's applied torque).
    Measured,
    /// The commanded torque only: the commands are a function of the state along the
    /// controller's trajectories, so the torques' effect is not identifiable from them.
    Commanded,
}

impl TorqueSignal {
    /// The torques of `r` this signal records.
    pub fn of<'a>(&self, r: &'a Rollout<8, 4>) -> &'a [Torques] {
        match self {
            Self::Measured => &r.controls,
            Self::Commanded => &r.commands,
        }
    }
}

/// The joint-space PD controller of the babbling roll-outs, `u = −K_p q − K_d q̇` (the
/// robot needs no model to run it): `K_p` the torque limit per 0.5 rad, `K_d = K_p / 10` s.
pub fn babbling_controller(task: &BalanceTask) -> impl Fn(usize, &State) -> Torques + Sync {
    let kp = Torques::from(task.torque_limits) / 0.5;
    move |_, x: &State| Torques::from_fn(|i, _| -kp[i] * x[i] - 0.1 * kp[i] * x[4 + i])
}

/// What a PMP-M run carries between its episodes.
struct ModelRun {
    model: LearnedRobot,
    /// The trust region's reference ([`PlanFrom::BestRollout`]): the cheapest executed
    /// roll-out of the run, or of its last [`ModelLearning::reference_window`] episodes,
    /// with its states and commanded torques continued over the horizon.
    references: WindowMinimum<(Vec<State>, Vec<Torques>)>,
    /// The episodes planned so far (0 while the babbling and demonstrations are learned).
    episode: usize,
}

impl ModelRun {
    /// Offers the cheapest of `rollouts` (the earliest among equal costs) as a reference.
    fn keep_best(&mut self, task: &BalanceTask, rollouts: &[Rollout<8, 4>]) {
        let mut cheapest: Option<&Rollout<8, 4>> = None;
        for r in rollouts {
            let c = r.cost.total();
            if c.is_finite() && cheapest.is_none_or(|b| c < b.cost.total()) {
                cheapest = Some(r);
            }
        }
        if let Some(r) = cheapest {
            self.references.offer(self.episode, r.cost.total(), || {
                continued(task, &r.states, &r.commands)
            });
        }
    }

    /// The first linearisation `from` asks for.
    fn first_guess(&self, task: &BalanceTask, from: PlanFrom) -> (Vec<State>, Vec<Torques>) {
        match (self.references.front(), from) {
            (Some((states, controls)), PlanFrom::BestRollout) => (states.clone(), controls.clone()),
            _ => held_start(task),
        }
    }
}

/// The cheapest of the items offered in the last `window` episodes (of all, with `window`
/// 0): a sliding-window minimum, kept as a queue whose episodes rise and whose costs never
/// fall, so that its front is the answer; the earliest wins among equal costs.
struct WindowMinimum<T> {
    window: usize,
    /// `(episode, cost, item)`.
    queue: std::collections::VecDeque<(usize, f64, T)>,
    /// Each time the front changed: its episode and cost.
    history: Vec<(usize, f64)>,
}

impl<T> WindowMinimum<T> {
    fn new(window: usize) -> Self {
        Self {
            window,
            queue: std::collections::VecDeque::new(),
            history: Vec::new(),
        }
    }

    /// The cheapest item in the window.
    fn front(&self) -> Option<&T> {
        self.queue.front().map(|e| &e.2)
    }

    /// Offers an item of `episode` (never earlier than the last offered): it displaces
    /// every kept item that costs more, since it is newer (made only if it is kept).
    fn offer(&mut self, episode: usize, cost: f64, item: impl FnOnce() -> T) {
        while self.queue.back().is_some_and(|e| e.1 > cost) {
            self.queue.pop_back();
        }
        if self.window == 0 && !self.queue.is_empty() {
            return;
        }
        if self.queue.is_empty() {
            self.history.push((episode, cost));
        }
        self.queue.push_back((episode, cost, item()));
    }

    /// Moves the window to end at `episode`: items older than its last `window` episodes
    /// leave, except the newest, so that there always is a reference once one was offered.
    fn advance(&mut self, episode: usize) {
        while self.window > 0
            && self.queue.len() > 1
            && self
                .queue
                .front()
                .is_some_and(|e| e.0 + self.window < episode)
        {
            self.queue.pop_front();
            let next = self.queue.front().expect("one is left");
            self.history.push((next.0, next.1));
        }
    }
}

/// An executed roll-out over the whole horizon: a fallen one continued as [`held_from`]
/// its last state.
fn continued(
    task: &BalanceTask,
    states: &[State],
    commands: &[Torques],
) -> (Vec<State>, Vec<Torques>) {
    let last = *states.last().expect("a roll-out has its start");
    let (rest, hold) = held_from(task, &last, task.horizon + 1 - states.len());
    let mut xs = states.to_vec();
    xs.extend_from_slice(&rest[1..]);
    let mut us: Vec<Torques> = commands.iter().take(states.len() - 1).copied().collect();
    us.extend_from_slice(&hold);
    (xs, us)
}

/// A trust region's reference as a table: per step the state and the commanded torque
/// (the last step, which has none, repeats the one before).
pub fn reference_table(states: &[State], controls: &[Torques]) -> Table {
    let mut header: Vec<String> = Vec::new();
    for suffix in ["", "_vel", "_torque"] {
        for j in JOINTS {
            header.push(format!("{j}{suffix}"));
        }
    }
    let rows = states
        .iter()
        .enumerate()
        .map(|(t, x)| {
            let u = controls[t.min(controls.len() - 1)];
            x.iter().chain(u.iter()).copied().collect()
        })
        .collect();
    Table {
        name: "reference.csv".into(),
        header,
        rows,
    }
}

/// PMP-M's trust region outside its run (`--model FILE` of a training that had one): the
/// first guess and reference of every plan, and `λ_u`.
#[derive(Clone, Debug, PartialEq)]
pub struct TrustRegion {
    /// The reference states `x_1 .. x_T`.
    pub states: Vec<State>,
    /// The reference torques `u_1 .. u_{T-1}`.
    pub controls: Vec<Torques>,
    /// `λ_u` ([`ModelLearning::imitation`]).
    pub weight: f64,
    /// `[w_q, w_q̇]` ([`ModelLearning::tracking`]).
    pub tracking: [f64; 2],
}

impl ModelLearning {
    /// The model of a new run: empty, or seeded with the babbling roll-outs (their noise
    /// from the fixed stream `(0, BABBLING, i)`: the same for every run and seed).
    fn start(&self, task: &BalanceTask) -> Result<ModelRun, PlanError> {
        let lwr = RobotLwr::new(self.lwr.clone()).map_err(PlanError::BadProblem)?;
        let mut model = LearnedRobot::new(lwr, task.dt);
        let pd = babbling_controller(task);
        let mut data: Vec<_> = (0..self.babbling_rollouts)
            .map(|i| {
                task.rollout(
                    &pd,
                    &mut crate::rng::stream(0, &[crate::rng::purpose::BABBLING, i as u64]),
                )
            })
            .collect();
        if self.demonstrations > 0 {
            let teacher = BalancePmp::upright_example(task).plan(
                task,
                0.1,
                TorqueLimits::Hard,
                &BalancePmpPrimitive::planner_settings(),
            )?;
            data.extend((0..self.demonstrations).map(|i| {
                let path = [crate::rng::purpose::DEMONSTRATION, i as u64];
                task.rollout(&teacher.controller, &mut crate::rng::stream(0, &path))
            }));
        }
        self.learn(&mut model, &data);
        let mut run = ModelRun {
            model,
            references: WindowMinimum::new(self.reference_window),
            episode: 0,
        };
        run.keep_best(task, &data);
        Ok(run)
    }

    /// Whether plans start from the run's best roll-out, inside a trust region around it.
    pub fn has_trust_region(&self) -> bool {
        self.plan_from == PlanFrom::BestRollout
    }

    fn learn(&self, model: &mut LearnedRobot, rollouts: &[Rollout<8, 4>]) {
        model.learn(
            rollouts
                .iter()
                .map(|r| (r.states.as_slice(), self.torques.of(r))),
        );
    }
}

impl BalancePmpPrimitive {
    /// The stiffness of the soft torque-limit pull ([`TorqueLimits::Soft`]).
    pub const STIFFNESS: f64 = 10.0;

    /// The cap on sweeps per stage of the plans inside a learning run that does not set
    /// `planner_sweeps`: half of [`Self::planner_settings`]' (README, "Speed": as good
    /// learned policies in 60 % of the time). Plans outside learning keep 20.
    pub const TRAINING_SWEEPS: usize = 10;

    /// The planner settings for the balancing robot: roll-out linearisation with the
    /// Riccati pass, converged when a full step is expected to lower the cost by less than
    /// 1e-4 of it, at most 20 sweeps per stage (README, "Speed").
    pub fn planner_settings() -> AicoSettings {
        AicoSettings {
            max_sweeps: 20,
            stop: 1e-4,
            linearise_on: planner::aico::LinearisationPoint::Rollout,
            ..Default::default()
        }
    }

    /// The primitive with within-phase weight `kappa` and the default planner.
    pub fn new(kappa: f64) -> Self {
        Self {
            kappa,
            torque_limits: TorqueLimits::Hard,
            aico: Self::planner_settings(),
            phases: 2,
            fixed_via_velocities: false,
            warm_start: false,
            replan_every: None,
            model_learning: None,
            model: None,
            trust: None,
        }
    }

    /// The plan behind a controller (no covariances), from `warm` (a mean and its
    /// controls) if given; a warm start that does not converge falls back to the cold
    /// one.
    fn controller_plan(
        &self,
        theta: &[f64],
        task: &BalanceTask,
        warm: Option<(&[State], &[Torques])>,
    ) -> Result<Plan<8, 4>, PlanError> {
        if let Some(model) = &self.model {
            return self.plan_on_learned(theta, task, model);
        }
        let pmp = BalancePmp {
            theta: theta.to_vec(),
        };
        let settings = AicoSettings {
            covariance: false,
            ..self.aico.clone()
        };
        if let Some((mean, controls)) = warm {
            let cost = pmp.cost(task, self.kappa);
            let quick = AicoSettings {
                max_sweeps: WARM_SWEEPS,
                ..settings.clone()
            };
            let warm_plan =
                plan_constrained(task, cost, self.torque_limits, &quick, mean, controls, true);
            if let Ok(p) = warm_plan
                && p.converged
            {
                return Ok(p);
            }
        }
        pmp.plan(task, self.kappa, self.torque_limits, &settings)
    }

    /// The plan of `theta` on a learned model (no covariances).
    fn plan_on_learned(
        &self,
        theta: &[f64],
        task: &BalanceTask,
        model: &LearnedRobot,
    ) -> Result<Plan<8, 4>, PlanError> {
        let settings = AicoSettings {
            covariance: false,
            ..self.aico.clone()
        };
        BalancePmp {
            theta: theta.to_vec(),
        }
        .plan_on(model, task, self.kappa, self.torque_limits, &settings)
    }

    /// The plan of `theta` on a PMP-M run's model: inside the trust region around the
    /// run's best roll-out if its settings ask for one (no covariances).
    fn plan_in_run(
        &self,
        theta: &[f64],
        task: &BalanceTask,
        run: &ModelRun,
        learning: &ModelLearning,
    ) -> Result<Plan<8, 4>, PlanError> {
        if !learning.has_trust_region() {
            return self.plan_on_learned(theta, task, &run.model);
        }
        let settings = AicoSettings {
            covariance: false,
            ..self.aico.clone()
        };
        let (states, controls) = run.first_guess(task, learning.plan_from);
        let trust = TrustRegion {
            states,
            controls,
            weight: learning.imitation,
            tracking: learning.tracking,
        };
        self.plan_in_trust_region(theta, task, &run.model, &trust, &settings)
    }

    /// The plan of `theta` on `model` from `trust`'s reference, paying `λ_u ‖u_k − ū_k‖²`
    /// for leaving its torques ([`planner::Imitating`]) and, if set, for leaving its states
    /// ([`planner::Tracking`]).
    fn plan_in_trust_region(
        &self,
        theta: &[f64],
        task: &BalanceTask,
        model: &LearnedRobot,
        trust: &TrustRegion,
        settings: &AicoSettings,
    ) -> Result<Plan<8, 4>, PlanError> {
        let [w_q, w_v] = trust.tracking;
        let cost = planner::Tracking {
            inner: planner::Imitating {
                inner: BalancePmp {
                    theta: theta.to_vec(),
                }
                .cost(task, self.kappa),
                reference: &trust.controls,
                weight: trust.weight,
            },
            reference: &trust.states,
            weights: State::from_fn(|i, _| if i < 4 { w_q } else { w_v }),
        };
        plan_constrained_on(
            model,
            task,
            cost,
            self.torque_limits,
            settings,
            &trust.states,
            &trust.controls,
            false,
        )
    }

    /// The plan of parameters `theta` on `task`.
    pub fn plan(&self, theta: &[f64], task: &BalanceTask) -> Result<Plan<8, 4>, PlanError> {
        if let (Some(model), Some(trust)) = (&self.model, &self.trust)
            && (trust.states[0] - task.start_state()).amax() < 1e-9
            && trust.states.len() == task.horizon
        {
            return self.plan_in_trust_region(theta, task, model, trust, &self.aico);
        }
        if let Some(model) = &self.model {
            return BalancePmp {
                theta: theta.to_vec(),
            }
            .plan_on(&**model, task, self.kappa, self.torque_limits, &self.aico);
        }
        BalancePmp {
            theta: theta.to_vec(),
        }
        .plan(task, self.kappa, self.torque_limits, &self.aico)
    }
}

impl BalancePmpPrimitive {
    /// The controller of `plan`: re-planned every [`Self::replan_every`] steps if set
    /// (on the analytic model).
    fn replanned(
        &self,
        theta: &[f64],
        task: &BalanceTask,
        plan: Plan<8, 4>,
    ) -> Box<dyn Controller<8, 4>> {
        match self.replan_every {
            Some(every) if self.model.is_none() => {
                let cost = planner::CostSum {
                    terms: vec![(
                        1.0,
                        BalancePmp {
                            theta: theta.to_vec(),
                        }
                        .cost(task, self.kappa),
                    )],
                };
                Box::new(Replanning::new(
                    task,
                    cost,
                    self.torque_limits,
                    &self.aico,
                    every,
                    plan,
                ))
            }
            _ => Box::new(plan.controller),
        }
    }
}

impl Primitive<BalanceTask, 8, 4> for BalancePmpPrimitive {
    fn space(&self, task: &BalanceTask) -> ParamSpace {
        let mut space = BalancePmp::space_n(task, self.phases);
        if self.fixed_via_velocities {
            for i in 1..self.phases {
                for j in JOINTS {
                    space = space.fix(&format!("g{i}_{j}_vel"), 0.0);
                }
            }
        }
        space
    }

    fn initial(&self, task: &BalanceTask) -> Vec<f64> {
        let space = self.space(task);
        let mut theta = BalancePmp::initial_n(task, self.phases).theta;
        for (i, v) in theta.iter_mut().enumerate() {
            if space.lower[i] == space.upper[i] {
                *v = space.lower[i];
            }
        }
        theta
    }

    fn controller(
        &self,
        theta: &[f64],
        task: &BalanceTask,
    ) -> Result<Box<dyn Controller<8, 4>>, PlanError> {
        let plan = self.controller_plan(theta, task, None)?;
        Ok(self.replanned(theta, task, plan))
    }

    fn controller_in_run(
        &self,
        theta: &[f64],
        task: &BalanceTask,
        memory: &mut RunMemory,
    ) -> Result<Box<dyn Controller<8, 4>>, PlanError> {
        if let Some(learning) = &self.model_learning {
            if memory.is_none() {
                *memory = Some(Box::new(learning.start(task)?));
            }
            let run = memory
                .as_mut()
                .and_then(|m| m.downcast_mut::<ModelRun>())
                .expect("a PMP-M run's memory");
            run.episode += 1;
            run.references.advance(run.episode);
            return Ok(Box::new(
                self.plan_in_run(theta, task, run, learning)?.controller,
            ));
        }
        if !self.warm_start {
            return self.controller(theta, task);
        }
        if memory.is_none() {
            *memory = Some(Box::new(WarmStarts::default()));
        }
        let starts = memory
            .as_mut()
            .and_then(|m| m.downcast_mut::<WarmStarts>())
            .expect("a warm-started run's memory");
        let z = self.space(task).to_unit(theta);
        let plan = self.controller_plan(theta, task, starts.nearest(&z))?;
        starts.keep(z, &plan);
        Ok(self.replanned(theta, task, plan))
    }

    fn learns_from_rollouts(&self) -> bool {
        self.model_learning.is_some()
    }

    fn observe_in_run(
        &self,
        task: &BalanceTask,
        rollouts: &[Rollout<8, 4>],
        memory: &mut RunMemory,
    ) {
        let (Some(learning), Some(run)) = (
            &self.model_learning,
            memory.as_mut().and_then(|m| m.downcast_mut::<ModelRun>()),
        ) else {
            return;
        };
        learning.learn(&mut run.model, rollouts);
        run.keep_best(task, rollouts);
    }

    fn controller_after_run(
        &self,
        theta: &[f64],
        task: &BalanceTask,
        memory: &RunMemory,
    ) -> Result<Box<dyn Controller<8, 4>>, PlanError> {
        match (
            memory.as_ref().and_then(|m| m.downcast_ref::<ModelRun>()),
            &self.model_learning,
        ) {
            (Some(run), Some(learning)) => Ok(Box::new(
                self.plan_in_run(theta, task, run, learning)?.controller,
            )),
            _ => self.controller(theta, task),
        }
    }

    fn learned_in_run(&self, memory: &RunMemory) -> Vec<Table> {
        let (Some(run), Some(learning)) = (
            memory.as_ref().and_then(|m| m.downcast_ref::<ModelRun>()),
            &self.model_learning,
        ) else {
            return Vec::new();
        };
        let mut tables = vec![model_table(&run.model)];
        if let (true, Some((states, controls))) =
            (learning.has_trust_region(), run.references.front())
        {
            tables.push(reference_table(states, controls));
            tables.push(Table {
                name: "reference_history.csv".into(),
                header: vec!["episode".into(), "rollout_cost".into()],
                rows: run
                    .references
                    .history
                    .iter()
                    .map(|&(e, c)| vec![e as f64, c])
                    .collect(),
            });
        }
        tables
    }
}

/// A learned model's data as a table (`x`, `u`, `q̈` per point, oldest first).
pub fn model_table(model: &LearnedRobot) -> Table {
    let mut header: Vec<String> = Vec::new();
    for j in JOINTS {
        header.push(j.to_string());
    }
    for j in JOINTS {
        header.push(format!("{j}_vel"));
    }
    for j in JOINTS {
        header.push(format!("{j}_torque"));
    }
    for j in JOINTS {
        header.push(format!("{j}_acc"));
    }
    Table {
        name: "model.csv".into(),
        header,
        rows: model
            .lwr
            .samples()
            .map(|s| {
                s.x.iter()
                    .chain(s.u.iter())
                    .chain(s.accel.iter())
                    .copied()
                    .collect()
            })
            .collect(),
    }
}

/// The [`InitialGuess::HeldStart`] linearisation point: the start state, then its posture
/// standing still over the rest of the horizon, with the (clipped) torques that hold that
/// posture against gravity. Measured with the hand-set [`BalancePmp::upright_example`]
/// on Figure 11's arm starts (noise-free): holding the push's velocities too (a state the
/// robot cannot keep) made the first sweep diverge from -0.2, -0.4 and -0.6; at rest it
/// plans all seven and keeps balance from all but 1 (as the paper's PMP).
pub fn held_start(task: &BalanceTask) -> (Vec<State>, Vec<Torques>) {
    held_from(task, &task.start_state(), task.horizon)
}

/// [`held_start`] from any state `x1`, over `horizon` states.
pub fn held_from(task: &BalanceTask, x1: &State, horizon: usize) -> (Vec<State>, Vec<Torques>) {
    let q = [x1[0], x1[1], x1[2], x1[3]];
    let hold = task.clip(&Torques::from(task.robot.gravity_torques(&q)));
    let mut rest = *x1;
    rest.fixed_rows_mut::<4>(4).fill(0.0);
    let mut xs = vec![rest; horizon];
    xs[0] = *x1;
    (xs, vec![hold; horizon - 1])
}

/// How far inside the valid ranges the planner keeps the joint angles (rad). Our choice:
/// the plan should not graze a fall; small enough that the arm target 3 of Figure 10 stays
/// inside the arm's bound 3.14.
pub const JOINT_LIMIT_MARGIN: f64 = 0.05;
/// A stiffness of the planner's pull back inside the joint ranges (per rad² and step) that
/// works when it is switched on ([`BalanceTask::joint_limit_stiffness`]). Measured on
/// Figure 11's arm starts with a policy learned without it (noise-free roll-outs): 0 plans
/// through a fallen posture at 0.5; 1 keeps balance over [-0.6, 0.5]; 100, 1e4 and 1e6
/// fall or cost 20-1000x more at -0.6, where stiff pulls on the early sweeps' trajectories
/// trap the line search.
pub const JOINT_LIMIT_STIFFNESS: f64 = 1.0;

/// A cost with the balancing task's known constraints.
pub type Constrained<C> = StateLimited<ControlLimited<C, 4>, 8>;

/// The planner's bounds on the joint angles: the valid ranges, [`JOINT_LIMIT_MARGIN`]
/// inside them (velocities unbounded).
pub fn planner_joint_limits(task: &BalanceTask) -> (State, State) {
    let m = JOINT_LIMIT_MARGIN;
    let lo = State::from_fn(|i, _| {
        if i < 4 {
            task.valid[i][0] + m
        } else {
            f64::NEG_INFINITY
        }
    });
    let hi = State::from_fn(|i, _| {
        if i < 4 {
            task.valid[i][1] - m
        } else {
            f64::INFINITY
        }
    });
    (lo, hi)
}

/// `inner` with the task's known constraints `c_p` (paper eq. 2): the torque limits as
/// a cost when they are [`TorqueLimits::Soft`] (hard limits are the solver's, and cost
/// nothing here) and the valid joint ranges (see [`planner_joint_limits`], stiffness
/// [`BalanceTask::joint_limit_stiffness`]).
pub fn constrained<C>(task: &BalanceTask, inner: C, limits: TorqueLimits) -> Constrained<C> {
    let torque_stiffness = match limits {
        TorqueLimits::Hard => 0.0,
        TorqueLimits::Soft(k) => k,
    };
    let (lo, hi) = planner_joint_limits(task);
    StateLimited {
        inner: ControlLimited {
            inner,
            limits: Torques::from(task.torque_limits),
            stiffness: torque_stiffness,
        },
        lo,
        hi,
        stiffness: task.joint_limit_stiffness,
    }
}

/// The extrinsic cost of eq. 6 without its falling term (which has no gradient), as a
/// per-step cost: `(x_T - x_r)' R_E (x_T - x_r)` on the last state, `u' H_E u` on every
/// control, and `kappa` times the state term on every other step (`kappa = 1` is the
/// cost of a linear balance controller that keeps the robot upright at every step).
pub fn extrinsic_stage_cost(task: &BalanceTask, kappa: f64) -> ViaPointCost<8, 4> {
    let precision = State::from_fn(|i, _| if i < 4 { task.r_angle } else { task.r_velocity });
    ViaPointCost {
        phases: vec![Phase {
            end: (task.horizon - 1) as f64,
            target: task.rest_state(),
            precision,
            control: Torques::from_element(task.h_control),
        }],
        kappa,
        boundary: PhaseBoundary::Rounded,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The trust region's reference is the cheapest roll-out of the last `window` episodes
    /// (of all with 0), the earliest among equal costs, as a brute-force scan finds it; its
    /// history lists every change.
    #[test]
    fn the_reference_is_the_cheapest_of_its_window() {
        let mut rng = crate::rng::stream(3, &[]);
        for window in [0usize, 1, 2, 7, 30] {
            let mut w = WindowMinimum::new(window);
            let mut offered: Vec<(usize, f64)> = Vec::new();
            let mut changes = 0;
            for episode in 0..400 {
                // What the plan of `episode` uses: the items of the episodes before it.
                let before = w.front().copied();
                w.advance(episode);
                let live = offered
                    .iter()
                    .filter(|e| window == 0 || e.0 + window >= episode);
                let want = live
                    .fold(None::<(usize, f64)>, |b, e| match b {
                        Some(b) if b.1 <= e.1 => Some(b),
                        _ => Some(*e),
                    })
                    .or(offered.last().copied())
                    .map(|e| e.0);
                assert_eq!(
                    w.front().copied(),
                    want,
                    "window {window}, episode {episode}"
                );
                if w.front().copied() != before {
                    changes += 1;
                }
                // Costs drift down with repeats, as a run's do; some episodes offer none.
                let cost = ((100.0 - 0.2 * episode as f64) + 20.0 * rng.normal()).round();
                if episode % 5 != 3 {
                    let before = w.front().copied();
                    w.offer(episode, cost, || episode);
                    offered.push((episode, cost));
                    if w.front().copied() != before {
                        changes += 1;
                    }
                }
                if window == 0 {
                    assert!(w.queue.len() <= 1);
                }
            }
            assert_eq!(w.history.len(), changes, "window {window}");
            if window == 0 {
                assert!(w.history.windows(2).all(|h| h[1].1 < h[0].1));
            }
        }
    }

    fn plan_marked(v: f64) -> Plan<8, 4> {
        let task = BalanceTask::default();
        let mut p = BalancePmp::upright_example(&task)
            .plan(
                &task,
                0.1,
                TorqueLimits::Hard,
                &BalancePmpPrimitive::planner_settings(),
            )
            .unwrap();
        p.controls[0][0] = v;
        p
    }

    #[test]
    fn a_warm_start_is_the_nearest_kept_plan_within_the_distance_and_the_library_keeps_the_newest()
    {
        let mut starts = WarmStarts::default();
        let at = |x: f64| DVector::from_element(4, x);
        let (a, b) = (plan_marked(1.0), plan_marked(2.0));
        starts.keep(at(0.0), &a);
        starts.keep(at(0.05), &b);
        // 0.02 from b (distance 0.04), 0.07 from a (0.14, beyond the gate).
        let (_, c) = starts.nearest(&at(0.07)).unwrap();
        assert_eq!(c[0][0], 2.0);
        let (_, c) = starts.nearest(&at(-0.01)).unwrap();
        assert_eq!(c[0][0], 1.0);
        assert!(starts.nearest(&at(0.2)).is_none());
        for i in 0..WARM_LIBRARY {
            starts.keep(at(1.0 + i as f64), &b);
        }
        assert_eq!(starts.plans.len(), WARM_LIBRARY);
        assert!(
            starts.nearest(&at(0.0)).is_none(),
            "the oldest plans are gone"
        );
    }
}
