//! Numerical stress: random models and gaits over the whole valid parameter space,
//! at a size that fits CI (`PROPTEST_CASES` raises it for a soak:
//! `python benchmarks/soak.py`).
//!
//! The space: N 2-64 links, l1 0-20 mm (simplified and complete model), l2 5-80 mm,
//! friction factors 0-2, the tanh law with eps down to 1e-6 m/s and exact Coulomb,
//! link inertia 1e-9 to 1e-2 kg m^2, curvatures up to the physical limit of a segment
//! (`2 pi / l2`, a segment curled into a full circle), steps up to 50 ms, runs up to
//! 120 s. Asserted for every case: no panic, no NaN/Inf (a failure is a typed error,
//! never a silent NaN), friction only dissipates (the kinetic energy stays below what
//! the shape motion alone can carry) and the implicit solver's Coulomb stick is exact
//! (a snake that stops has exactly zero velocity and does not creep). Exact-Coulomb
//! steps whose solve carries no KKT certificate are counted; under a prescribed
//! curvature gait at most 1 % of the steps may lack one (asserted), and small, stiff
//! valve-driven snakes (where friction dominates inertia and a link can sit at rest at
//! the centre of mass) must certify every step (asserted at the end).
//!
//! Each property prints `stress NAME: C cases, S steps, 0 failures, U uncertified
//! Coulomb steps`.

use std::cell::Cell;

use proptest::prelude::*;
use proptest::test_runner::{FileFailurePersistence, TestRunner};
use softsnake::{
    rollout, Drive, FrictionLaw, Model, RolloutOptions, Serpentine, Simulator, SnakeError, SnakeModel, Solver,
    SquareWaveValves, Trajectory,
};

fn model_strategy() -> impl Strategy<Value = SnakeModel> {
    (
        2usize..=64,
        prop_oneof![Just(0.0), 1e-3..0.02f64],
        0.005..0.08f64,
        1e-3..1.0f64,
        prop_oneof![1e-9..1e-6f64, 1e-6..1e-4f64, 1e-4..1e-2f64],
        0.0..2.0f64,
        0.0..2.0f64,
        prop_oneof![1e-6..1e-5f64, 1e-5..1e-2f64],
        any::<bool>(),
    )
        .prop_map(|(n, l1, l2, mass, inertia, mu_t, mu_n, eps, coulomb)| SnakeModel {
            n_links: n,
            l1,
            l2,
            mass,
            inertia,
            mu_t,
            mu_n,
            friction: if coulomb {
                FrictionLaw::Coulomb
            } else {
                FrictionLaw::Tanh
            },
            friction_eps: eps,
            ..SnakeModel::paper_simulation()
        })
}

/// Cases per property: `PROPTEST_CASES` (default 24) divided by `div` (at least 2).
fn cases(div: u32) -> u32 {
    let base: u32 = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(24);
    (base / div).max(2)
}

/// Runs `test` on `cases` random values; `test` returns the solver steps it ran and
/// how many of them were implicit Coulomb steps whose solve could not be certified.
/// Prints the counts; a failure panics with the shrunk case.
fn check<S>(name: &str, cases: u32, strategy: S, test: impl Fn(S::Value) -> Result<(u64, u64), TestCaseError>)
where
    S: Strategy,
    S::Value: std::fmt::Debug,
{
    // a failing case's seed is saved to tests/stress.proptest-regressions (commit it)
    // and replayed first by every later run
    let mut runner = TestRunner::new(ProptestConfig {
        cases,
        source_file: Some(file!()),
        failure_persistence: Some(Box::new(FileFailurePersistence::WithSource("proptest-regressions"))),
        ..ProptestConfig::default()
    });
    let (runs, steps, uncertified) = (Cell::new(0u64), Cell::new(0u64), Cell::new(0u64));
    let result = runner.run(&strategy, |v| {
        let (s, u) = test(v)?;
        runs.set(runs.get() + 1);
        steps.set(steps.get() + s);
        uncertified.set(uncertified.get() + u);
        Ok(())
    });
    match result {
        Ok(()) => println!(
            "stress {name}: {} cases, {} steps, 0 failures, {} uncertified Coulomb steps",
            runs.get(),
            steps.get(),
            uncertified.get()
        ),
        Err(e) => panic!("stress {name}: 1 failure after {} passing cases: {e}", runs.get()),
    }
}

/// Every property test of the project saves its failing cases beside its source
/// (`<file>.proptest-regressions`, committed and replayed first by every run): no
/// proptest configuration turns the persistence off or leaves it to proptest's default
/// (which writes elsewhere for a library's modules).
#[test]
fn every_proptest_persists_its_failures_beside_its_source() {
    fn rust_files(dir: &std::path::Path, out: &mut Vec<std::path::PathBuf>) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                rust_files(&path, out);
            } else if path.extension().is_some_and(|e| e == "rs") {
                out.push(path);
            }
        }
    }
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    for dir in ["src", "tests", "benches", "examples"] {
        rust_files(&root.join(dir), &mut files);
    }
    let persisted = "failure_persistence: Some(Box::new(FileFailurePersistence::WithSource(\"proptest-regressions\")))";
    // (the needles split, so that this file's own source does not match them)
    let (config, runner, property) = (
        ["ProptestConfig", "{"].join(" "),
        ["TestRunner", "new("].join("::"),
        ["proptest!", "{"].join(" "),
    );
    let mut checked = 0;
    for path in files {
        let text = std::fs::read_to_string(&path).unwrap();
        let configs = text.matches(&config).count();
        let runs = text.matches(&runner).count() + text.matches(&property).count();
        assert!(
            configs >= runs,
            "{}: a proptest without its own ProptestConfig",
            path.display()
        );
        if configs == 0 {
            continue;
        }
        assert_eq!(
            text.matches(persisted).count(),
            configs,
            "{}: every ProptestConfig sets {persisted}",
            path.display()
        );
        checked += configs;
    }
    assert!(checked >= 3, "found {checked} proptest configurations");
}

/// A Serpentine gait with every curvature within the physical limit `2 pi / l2`:
/// amplitude `a` of the limit, then a bias of `b` times what is left.
fn gait(spec: &SnakeModel, a: f64, omega: f64, b: f64) -> (Serpentine, f64) {
    let lim = spec.kappa_limit();
    let amp = a * lim;
    let mut g = Serpentine::new(amp, omega);
    g.bias = vec![b * (1.0 - 1e-12) * (lim - amp); spec.n_links - 1];
    (g, amp)
}

fn finite(tr: &Trajectory) -> Result<(), TestCaseError> {
    prop_assert!(tr.com.iter().all(|c| c[0].is_finite() && c[1].is_finite()));
    prop_assert!(tr.com_vel.iter().all(|c| c[0].is_finite() && c[1].is_finite()));
    prop_assert!(tr.heading.iter().chain(&tr.heading_rate).all(|h| h.is_finite()));
    prop_assert!(tr.links.iter().all(|c| c[0].is_finite() && c[1].is_finite()));
    Ok(())
}

/// Bounded energy: friction only removes energy, so the body's motion is driven by the
/// shape motion alone. Its scale: link angular rates up to sum_j l2 |kappa_dot_j| <=
/// (N-1) l2 A omega, link speeds up to a body length times that; a blow-up exceeds this
/// bound (with a margin of 10 for the rotation the shape changes induce) by orders of
/// magnitude.
fn energy_bounded(spec: &SnakeModel, amp: f64, omega: f64, tr: &Trajectory) -> Result<(), TestCaseError> {
    let n = spec.n_links as f64;
    let rate = 2.0 * (n - 1.0) * spec.l2 * amp * omega;
    let v_max = spec.body_length() * rate;
    let ke_bound = 10.0 * 0.5 * n * (spec.mass * v_max * v_max + spec.inertia * rate * rate);
    let ke_max = tr.kinetic_energy.iter().fold(0.0f64, |a, &b| a.max(b));
    prop_assert!(
        ke_max <= 1.0001 * ke_bound + 1e-300,
        "KE {} above the bound {}",
        ke_max,
        ke_bound
    );
    Ok(())
}

fn certified(tr: &Trajectory) -> Result<(), TestCaseError> {
    prop_assert!(
        tr.contact_uncertified * 100 <= tr.steps,
        "{} of {} Coulomb steps uncertified",
        tr.contact_uncertified,
        tr.steps
    );
    Ok(())
}

fn run(model: &Model, drive: Drive, duration: f64, dt: f64, solver: Solver) -> Result<Trajectory, TestCaseError> {
    let opts = RolloutOptions {
        duration,
        dt,
        solver,
        record_dt: duration / 10.0,
    };
    rollout(model, drive, &opts).map_err(|e| TestCaseError::fail(format!("{e}")))
}

/// One implicit rollout of a random curvature gait: finite, certified, dissipative.
fn implicit_gait_case(
    spec: &SnakeModel,
    a: f64,
    omega: f64,
    b: f64,
    dt: f64,
    duration: f64,
) -> Result<(u64, u64), TestCaseError> {
    let model = Model::new(spec.clone()).unwrap();
    let (g, amp) = gait(spec, a, omega, b);
    let tr = run(&model, Drive::Curvature(g), duration, dt, Solver::Implicit)?;
    finite(&tr)?;
    certified(&tr)?;
    energy_bounded(spec, amp, omega, &tr)?;
    Ok((tr.steps, tr.contact_uncertified))
}

/// The implicit solver stays finite and dissipative at any step up to 50 ms, for
/// curvatures up to the physical limit of a segment.
#[test]
fn implicit_solver_is_finite_and_dissipative() {
    let strategy = (
        model_strategy(),
        0.0..1.0f64,
        0.1..12.0f64,
        -1.0..1.0f64,
        prop_oneof![1e-4..1e-3f64, 1e-3..5e-2f64],
    );
    check(
        "implicit_curvature_gait",
        cases(1),
        strategy,
        |(spec, a, omega, b, dt)| implicit_gait_case(&spec, a, omega, b, dt, (200.0 * dt).clamp(0.05, 2.0)),
    );
}

/// Long runs (30-120 s) at steps of 5-50 ms: nothing accumulates into a blow-up.
#[test]
fn implicit_solver_long_runs_stay_finite_and_dissipative() {
    let strategy = (
        model_strategy(),
        0.0..1.0f64,
        0.1..6.0f64,
        -1.0..1.0f64,
        5e-3..5e-2f64,
        30.0..120.0f64,
    );
    check(
        "implicit_long_runs",
        cases(8),
        strategy,
        |(spec, a, omega, b, dt, duration)| implicit_gait_case(&spec, a, omega, b, dt, duration),
    );
}

/// The valve-driven snake (actuator dynamics) is finite for any pressure and
/// frequency, with both friction laws, and its curvatures stay within the actuator's.
#[test]
fn valve_gait_is_finite() {
    let strategy = (model_strategy(), 0.05..5.0f64, 0.0..10.0f64, 1e-3..5e-2f64);
    check("implicit_valve_gait", cases(1), strategy, |(spec, f, p, dt)| {
        let model = Model::new(spec).unwrap();
        let tr = run(
            &model,
            Drive::SquareWave(SquareWaveValves::new(f, p)),
            2.0,
            dt,
            Solver::Implicit,
        )?;
        finite(&tr)?;
        let k_max = model.spec().actuator.kappa_max;
        prop_assert!(tr.kappa.iter().all(|k| k.abs() <= k_max * 1.0001));
        Ok((tr.steps, tr.contact_uncertified))
    });
}

/// The tanh law's relaxation time `eps / (mu g)`, s: the time constant of a sliding
/// link's velocity (the stiffest part of the explicit solvers' problem).
fn relaxation_time(spec: &SnakeModel) -> f64 {
    spec.friction_eps / (spec.mu_t.max(spec.mu_n).max(1e-3) * spec.gravity)
}

/// The largest stable step of an explicit solver, in relaxation times: the smallest
/// over the scenarios of the soak's measured largest stable step (the table "Largest
/// stable step over 30 s" that `benchmarks/soak.py` writes to `benchmarks/soak.md`),
/// each divided by its scenario's relaxation time (the scenarios of
/// `benchmarks/work_precision.py`: `complete` is `paper_robot`, the others
/// `paper_simulation`, with their tanh law).
fn stable_steps(solver: &str) -> f64 {
    let soak = include_str!("../benchmarks/soak.md");
    let mut ratios = Vec::new();
    for line in soak.lines() {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        // | scenario | law | solver | largest stable | smallest unstable | why |
        if cells.len() < 6 || cells[3] != solver || !cells[2].starts_with("tanh") {
            continue;
        }
        let Some(ms) = cells[4].strip_suffix(" ms").and_then(|v| v.parse::<f64>().ok()) else {
            continue;
        };
        let eps: f64 = cells[2]["tanh ".len()..].parse().expect("the law's eps");
        let base = match cells[1] {
            "complete" => SnakeModel::paper_robot(),
            _ => SnakeModel::paper_simulation(),
        };
        let spec = SnakeModel {
            friction_eps: eps,
            ..base
        };
        ratios.push(1e-3 * ms / relaxation_time(&spec));
    }
    assert!(
        ratios.len() >= 4,
        "benchmarks/soak.md has no largest stable steps of {solver}"
    );
    ratios.into_iter().fold(f64::INFINITY, f64::min)
}

#[test]
fn the_soaks_stable_steps_are_read() {
    // benchmarks/soak.md: euler 0.274 ms (circling: eps 1e-3, mu_n 0.9), rk4 0.9 ms
    // (complete: mu_n 0.68), 2.42 and 6.00 relaxation times
    assert!((stable_steps("euler") - 2.42).abs() < 0.01, "{}", stable_steps("euler"));
    assert!((stable_steps("rk4") - 6.00).abs() < 0.01, "{}", stable_steps("rk4"));
}

/// The explicit solvers with the tanh law at any step: they are only conditionally
/// stable, but a run either stays finite or fails with a typed `NonFinite` error (never
/// a panic, never NaN in a result). Inside the soak's measured stability limit
/// ([`stable_steps`] relaxation times; dopri5 picks its own steps, always inside) a
/// `NonFinite` error is a failure; within a fifth of the relaxation time the energy is
/// bounded.
#[test]
fn explicit_solvers_stay_finite_or_fail_cleanly() {
    let limits = [("euler", stable_steps("euler")), ("rk4", stable_steps("rk4"))];
    let strategy = (
        model_strategy(),
        0.0..1.0f64,
        0.1..12.0f64,
        -1.0..1.0f64,
        prop_oneof![
            Just(Solver::Euler),
            Just(Solver::Rk4),
            Just(Solver::Dopri5 { rtol: 1e-6, atol: 1e-9 })
        ],
        -6.0..-2.0f64,
    );
    check(
        "explicit_solvers",
        cases(1),
        strategy,
        |(mut spec, a, omega, b, solver, log_dt)| {
            spec.friction = FrictionLaw::Tanh;
            spec.friction_eps = spec.friction_eps.max(1e-4);
            let model = Model::new(spec.clone()).unwrap();
            let (g, amp) = gait(&spec, a, omega, b);
            let dt = 10f64.powf(log_dt);
            let duration = (2000.0 * dt).min(0.2);
            let opts = RolloutOptions {
                duration,
                dt,
                solver,
                record_dt: duration / 10.0,
            };
            let relax = relaxation_time(&spec);
            let inside = limits
                .iter()
                .find(|(name, _)| *name == solver.name())
                .is_none_or(|&(_, steps)| dt <= steps * relax);
            match rollout(&model, Drive::Curvature(g), &opts) {
                Ok(tr) => {
                    finite(&tr)?;
                    if matches!(solver, Solver::Dopri5 { .. }) || dt < 0.2 * relax {
                        energy_bounded(&spec, amp, omega, &tr)?;
                    }
                    Ok((tr.steps, tr.contact_uncertified))
                }
                // beyond the stability limit a blow-up is the solver's, reported cleanly
                Err(SnakeError::NonFinite { .. }) if !inside => Ok((0, 0)),
                Err(e) => Err(TestCaseError::fail(format!(
                    "{} dt {dt} ({:.3} relaxation times, inside the stability limit: {inside}): {e}",
                    solver.name(),
                    dt / relax
                ))),
            }
        },
    );
}

/// Exact stick: a snake of constant shape (random constant curvatures) launched with a
/// random body velocity under exact Coulomb friction stops within the energy bound's
/// stopping time, then has exactly zero velocity and does not move again.
///
/// Stopping time: with `E = 1/2 (N m |p'|^2 + I psi'^2)` and the friction power at least
/// `m g mu_min sum_i |v_i| >= g mu_min sqrt(2 m c E)`, `c = m sum|rho|^2 / I`,
/// `d sqrt(E) / dt <= -g mu_min sqrt(m c / 2)`.
#[test]
fn implicit_coulomb_stick_is_exact() {
    let strategy = (
        model_strategy(),
        0.05..2.0f64,
        0.05..2.0f64,
        -0.5..0.5f64,
        (-0.1..0.1f64, -0.1..0.1f64, -3.0..3.0f64),
        prop_oneof![1e-4..1e-3f64, 1e-3..2e-2f64],
    );
    check(
        "implicit_coulomb_stick",
        cases(1),
        strategy,
        |(mut spec, mu_t, mu_n, b, (vx, vy, w), dt)| {
            spec.friction = FrictionLaw::Coulomb;
            spec.mu_t = mu_t;
            spec.mu_n = mu_n;
            let model = Model::new(spec.clone()).unwrap();
            let (g, _) = gait(&spec, 0.0, 1.0, b);
            let mut sim = Simulator::new(model, Drive::Curvature(g), Solver::Implicit).unwrap();
            sim.set_velocity([vx, vy], w).unwrap();
            let (e0, c) = {
                let o = sim.observe();
                let rho2: f64 = o.shape.rho.iter().map(|r| r[0] * r[0] + r[1] * r[1]).sum();
                let n = spec.n_links as f64;
                let c = spec.mass * rho2 / (n * spec.inertia + spec.mass * rho2);
                (o.kinetic_energy(), c)
            };
            let rate = spec.gravity * mu_t.min(mu_n) * (spec.mass * c / 2.0).sqrt();
            let t_stop = e0.sqrt() / rate;
            let n_steps = ((2.0 * t_stop / dt).ceil() as u64 + 20).min(200_000);
            let mut frozen: Option<Vec<f64>> = None;
            for k in 1..=n_steps {
                sim.advance(k as f64 * dt, dt)
                    .map_err(|e| TestCaseError::fail(format!("{e}")))?;
                let y = sim.state();
                if let Some(f) = &frozen {
                    prop_assert_eq!(&y[..6], &f[..], "stuck at step {}, then moved", k);
                } else if y[3] == 0.0 && y[4] == 0.0 && y[5] == 0.0 {
                    frozen = Some(y[..6].to_vec());
                }
            }
            prop_assert!(
                frozen.is_some(),
                "not stopped after {} s (bound {} s)",
                n_steps as f64 * dt,
                t_stop
            );
            Ok((n_steps, sim.uncertified_contact_steps()))
        },
    );
}

/// A small, stiff valve-driven snake (3 links of 5 mm, J = 1e-9 kg m^2) spins over its
/// middle link, which sits at rest at the centre of mass: its sticking rows have no
/// lever arm and no shape velocity, so their own round-off scale is only the round-off of
/// the rotation rows. Every step certifies (1328 of 2000 did not when the certificate
/// held such rows to their own scale alone).
#[test]
fn coulomb_steps_of_small_stiff_snakes_are_certified() {
    let spec = SnakeModel {
        n_links: 3,
        l1: 0.0,
        l2: 0.005,
        mass: 0.7089457198254733,
        inertia: 1e-9,
        mu_t: 0.3898784587457221,
        mu_n: 0.2577772381613626,
        friction: FrictionLaw::Coulomb,
        ..SnakeModel::paper_simulation()
    };
    let model = Model::new(spec).unwrap();
    let tr = run(
        &model,
        Drive::SquareWave(SquareWaveValves::new(0.05, 3.7648713012698214)),
        2.0,
        1e-3,
        Solver::Implicit,
    )
    .unwrap();
    assert_eq!(
        tr.contact_uncertified, 0,
        "{} of {} steps uncertified",
        tr.contact_uncertified, tr.steps
    );
}

/// Small, stiff snakes under valve gaits (N 2-8, l2 2-10 mm, J 1e-10 to 1e-7 kg m^2,
/// friction factors 0-2, exact Coulomb): the quasi-static regime where friction
/// dominates inertia. Every implicit step's solve carries a KKT certificate.
#[test]
fn coulomb_steps_of_small_stiff_valve_snakes_are_all_certified() {
    let strategy = (
        2usize..=8,
        prop_oneof![Just(0.0), 1e-3..0.02f64],
        0.002..0.010f64,
        1e-3..1.0f64,
        -10.0..-7.0f64,
        0.0..2.0f64,
        0.0..2.0f64,
        (0.05..5.0f64, 0.0..10.0f64),
        prop_oneof![5e-4..1e-3f64, 1e-3..2e-2f64],
    );
    check(
        "small_stiff_valve_snakes",
        cases(1) * 16,
        strategy,
        |(n, l1, l2, mass, log_j, mu_t, mu_n, (f, p), dt)| {
            let spec = SnakeModel {
                n_links: n,
                l1,
                l2,
                mass,
                inertia: 10f64.powf(log_j),
                mu_t,
                mu_n,
                friction: FrictionLaw::Coulomb,
                ..SnakeModel::paper_simulation()
            };
            let model = Model::new(spec).unwrap();
            let tr = run(
                &model,
                Drive::SquareWave(SquareWaveValves::new(f, p)),
                2.0,
                dt,
                Solver::Implicit,
            )?;
            finite(&tr)?;
            prop_assert_eq!(
                tr.contact_uncertified,
                0,
                "{} of {} steps uncertified",
                tr.contact_uncertified,
                tr.steps
            );
            Ok((tr.steps, tr.contact_uncertified))
        },
    );
}
