//! CMA-ES against the reference implementation's evaluation counts (pycma, default
//! options, 10-D, x0 = 1 and sigma0 = 0.5, Rosenbrock from x0 = 0, to f < 1e-8, median of
//! 11 seeds): sphere 1,360; ellipsoid (condition 1e6) 3,970; Rosenbrock 5,055.

use nalgebra::DVector;
use pmp::rng;
use pmp::search::{CmaEs, CmaSettings, Optimizer};

fn sphere(x: &DVector<f64>) -> f64 {
    x.norm_squared()
}

fn ellipsoid(x: &DVector<f64>) -> f64 {
    let n = x.len() as f64;
    x.iter()
        .enumerate()
        .map(|(i, v)| 1e6f64.powf(i as f64 / (n - 1.0)) * v * v)
        .sum()
}

fn rosenbrock(x: &DVector<f64>) -> f64 {
    (0..x.len() - 1)
        .map(|i| 100.0 * (x[i + 1] - x[i] * x[i]).powi(2) + (1.0 - x[i]).powi(2))
        .sum()
}

/// Evaluations (whole generations) until the best cost is below 1e-8.
fn evaluations(f: fn(&DVector<f64>) -> f64, x0: f64, seed: u64) -> usize {
    let mut es = CmaEs::new(
        DVector::from_element(10, x0),
        0.5,
        None,
        &CmaSettings::default(),
        rng::stream(seed, &[]),
    );
    let mut evals = 0;
    for _ in 0..100_000 {
        let xs = es.ask().to_vec();
        let fs: Vec<f64> = xs.iter().map(f).collect();
        evals += xs.len();
        if fs.iter().any(|&v| v < 1e-8) {
            return evals;
        }
        es.tell(&fs);
    }
    panic!("no convergence");
}

fn median_evaluations(f: fn(&DVector<f64>) -> f64, x0: f64) -> usize {
    let mut e: Vec<usize> = (0..11).map(|s| evaluations(f, x0, s)).collect();
    e.sort();
    e[5]
}

#[test]
fn evaluation_counts_are_within_1_5x_of_the_reference() {
    for (name, f, x0, reference) in [
        ("sphere", sphere as fn(&DVector<f64>) -> f64, 1.0, 1360.0),
        ("ellipsoid", ellipsoid, 1.0, 3970.0),
        ("rosenbrock", rosenbrock, 0.0, 5055.0),
    ] {
        let m = median_evaluations(f, x0) as f64;
        eprintln!("{name}: median {m} evaluations (reference {reference})");
        assert!(
            m <= 1.5 * reference && m >= reference / 1.5,
            "{name}: {m} vs {reference}"
        );
    }
}

#[test]
fn bounded_points_are_inside_the_box_and_breakdown_recovers() {
    let lo = DVector::from_element(3, 0.0);
    let hi = DVector::from_element(3, 1.0);
    let mut es = CmaEs::new(
        DVector::from_element(3, 0.5),
        0.3,
        Some((lo, hi)),
        &CmaSettings::default(),
        rng::stream(3, &[]),
    );
    for _ in 0..300 {
        let xs = es.ask().to_vec();
        assert!(xs.iter().all(|x| x.iter().all(|v| (0.0..=1.0).contains(v))));
        // Non-finite costs must not break the search.
        let fs: Vec<f64> = xs
            .iter()
            .enumerate()
            .map(|(i, x)| {
                if i % 2 == 0 {
                    f64::NAN
                } else {
                    (x - DVector::from_element(3, 0.2)).norm()
                }
            })
            .collect();
        es.tell(&fs);
        assert!(es.mean().iter().all(|m| m.is_finite()) && es.sigma() > 0.0);
    }
    assert!(
        (es.mean() - DVector::from_element(3, 0.2)).amax() < 0.02,
        "mean {}",
        es.mean()
    );
}

#[test]
fn restarts_keep_the_best_restart_as_the_result() {
    // A run that stalls (σ below tol_x) starts again from x0; its result, the mean it
    // reports, stays the best restart's even while the new restart explores.
    let settings = CmaSettings {
        restarts: 2,
        tol_x: 1e-4,
        ..CmaSettings::default()
    };
    let mut es = CmaEs::new(
        DVector::from_element(4, 1.0),
        0.5,
        None,
        &settings,
        rng::stream(7, &[]),
    );
    let mut best = f64::INFINITY;
    let mut worst_reported_after_first: f64 = 0.0;
    for _ in 0..2000 {
        let xs = es.ask().to_vec();
        let fs: Vec<f64> = xs.iter().map(sphere).collect();
        best = fs.iter().copied().fold(best, f64::min);
        es.tell(&fs);
        if es.restarts > 0 {
            worst_reported_after_first = worst_reported_after_first.max(sphere(&es.mean()));
        }
    }
    assert_eq!(es.restarts, 2, "two stalls, two restarts");
    // The sphere's stalled run ends with σ below 1e-4: its mean within about 1e-6 of 0.
    assert!(
        worst_reported_after_first < 1e-6,
        "reported a mean costing {worst_reported_after_first}"
    );
    assert!(sphere(&es.mean()) < 1e-6 && best < 1e-6);
}

#[test]
fn a_run_on_a_plateau_restarts_after_its_window_with_a_doubled_population() {
    // Flat costs: the best so far never falls, so each restart comes exactly when the
    // window of 10 + ⌈30 n / λ⌉ generations has passed; IPOP doubles λ each time.
    let settings = CmaSettings {
        restarts: 3,
        population_growth: 2.0,
        ..CmaSettings::default()
    };
    let n = 4;
    let mut es = CmaEs::new(
        DVector::from_element(n, 0.5),
        0.3,
        None,
        &settings,
        rng::stream(3, &[]),
    );
    let mut lambdas = vec![es.population()];
    let mut generations_between = vec![];
    let mut since = 0;
    while es.restarts < 3 {
        let xs = es.ask().to_vec();
        let fs = vec![1.0; xs.len()];
        es.tell(&fs);
        since += 1;
        if es.population() != *lambdas.last().unwrap() {
            lambdas.push(es.population());
            generations_between.push(since);
            since = 0;
        }
        assert!(since < 1000, "never restarted");
    }
    assert_eq!(lambdas, vec![8, 16, 32, 64]);
    let window = |l: usize| 10 + (30.0 * n as f64 / l as f64).ceil() as usize;
    assert_eq!(
        generations_between,
        vec![window(8) + 1, window(16) + 1, window(32) + 1]
    );
}

/// Counts this thread's heap allocations (the other tests' threads keep their own count).
struct Counting;

thread_local! {
    static ALLOCATIONS: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

unsafe impl std::alloc::GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        ALLOCATIONS.with(|a| a.set(a.get() + 1));
        unsafe { std::alloc::System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
        unsafe { std::alloc::System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static COUNTING: Counting = Counting;

fn allocations() -> usize {
    ALLOCATIONS.with(|a| a.get())
}

#[test]
fn asking_allocates_nothing_and_a_generation_allocates_the_same_for_any_population() {
    // A 33-D search (the balancing PMP's size) with λ = 14 and λ = 28: `ask` allocates
    // nothing, and `tell` no more for twice the samples (in the generations without
    // an eigendecomposition of C, which allocates its own and comes as often as it pays).
    let per_generation = |lambda: usize| {
        let n = 33;
        let mut es = CmaEs::new(
            DVector::from_element(n, 0.5),
            0.1,
            Some((DVector::zeros(n), DVector::from_element(n, 1.0))),
            &CmaSettings {
                population: Some(lambda),
                ..CmaSettings::default()
            },
            rng::stream(5, &[]),
        );
        let mut costs = vec![0.0; lambda];
        let (mut asked, mut told) = (0, usize::MAX);
        for g in 0..60 {
            let before = allocations();
            let xs = es.ask();
            for (c, x) in costs.iter_mut().zip(xs) {
                *c = sphere(x);
            }
            let mid = allocations();
            es.tell(&costs);
            if g >= 10 {
                asked += mid - before;
                told = told.min(allocations() - mid);
            }
        }
        (asked, told)
    };
    let (small, large) = (per_generation(14), per_generation(28));
    assert_eq!((small.0, large.0), (0, 0), "ask allocated");
    assert_eq!(small.1, large.1, "tell allocates per sample");
}
