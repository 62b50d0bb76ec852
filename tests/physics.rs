//! Invariants and behaviours of the body dynamics (docs/model.md section 3) and of
//! the valve gait (the shape of the paper's Fig. 17), for every solver.

use softsnake::{
    rollout, Drive, FrictionLaw, Model, RolloutOptions, Serpentine, SnakeError, SnakeModel, Solver, SquareWaveValves,
    Trajectory,
};

mod common;
use common::{run, TIGHT};

fn model(f: impl FnOnce(&mut SnakeModel)) -> Model {
    let mut s = SnakeModel::paper_simulation();
    f(&mut s);
    Model::new(s).unwrap()
}

fn all_solvers() -> Vec<(Solver, f64)> {
    vec![
        (Solver::Euler, 2e-5),
        (Solver::Rk4, 5e-5),
        (
            Solver::Dopri5 {
                rtol: 1e-9,
                atol: 1e-12,
            },
            1e-2,
        ),
        (Solver::Implicit, 1e-3),
    ]
}

/// Mean heading rate (rad/s) and mean path speed (m/s) after `t0`.
fn turn_rate_and_speed(tr: &Trajectory, t0: f64) -> (f64, f64) {
    let i0 = tr.t.iter().position(|&t| t >= t0).unwrap();
    let n = tr.t.len() - 1;
    let dt = tr.t[n] - tr.t[i0];
    let rate = (tr.heading[n] - tr.heading[i0]) / dt;
    let mut path = 0.0;
    for k in i0..n {
        path += ((tr.com[k + 1][0] - tr.com[k][0]).powi(2) + (tr.com[k + 1][1] - tr.com[k][1]).powi(2)).sqrt();
    }
    (rate, path / dt)
}

#[test]
fn frictionless_snake_keeps_its_com_and_angular_momentum() {
    let m = model(|s| {
        s.mu_t = 0.0;
        s.mu_n = 0.0;
    });
    let mut gait = Serpentine::paper();
    gait.bias = vec![3.0, -1.0, 0.0, 2.0];
    for (solver, dt) in all_solvers() {
        let tr = run(&m, Drive::Curvature(gait.clone()), 3.0, dt, solver, 0.05);
        let l0 = tr.angular_momentum[0];
        let max_com = tr.com.iter().map(|c| c[0].abs().max(c[1].abs())).fold(0.0, f64::max);
        let max_dl = tr.angular_momentum.iter().map(|l| (l - l0).abs()).fold(0.0, f64::max);
        println!(
            "{}: max |com| {max_com:e}, max |L - L0| {max_dl:e} (L0 = {l0:e})",
            solver.name()
        );
        assert!(max_com < 1e-14, "{}: the CoM moved {max_com}", solver.name());
        let tol = if solver == Solver::Euler { 1e-4 } else { 1e-9 };
        assert!(max_dl < tol * l0.abs(), "{}: L drifted by {max_dl}", solver.name());
        // the shape changes still turn the body (a geometric phase)
        let swing = tr.heading.iter().fold(0.0f64, |a, h| a.max(h.abs()));
        assert!(swing > 0.05, "{}", solver.name());
    }
}

#[test]
fn symmetric_gait_goes_straight_and_head_first() {
    for spec in [SnakeModel::paper_simulation(), SnakeModel::paper_robot()] {
        let m = Model::new(spec).unwrap();
        let tr = run(
            &m,
            Drive::Curvature(Serpentine::paper()),
            30.0,
            1e-3,
            Solver::Implicit,
            0.1,
        );
        let (rate, speed) = turn_rate_and_speed(&tr, 6.0);
        let end = tr.com[tr.com.len() - 1];
        println!(
            "l1={}: rate {rate:e} rad/s, speed {speed} m/s, end {end:?}",
            m.spec().l1
        );
        assert!(rate.abs() < 1e-9, "heading drifts: {rate}");
        // head first: the snake starts with heading 0, so it must go towards +x
        assert!(end[0] > 0.5, "{end:?}");
        // heading oscillates around a constant: the per-cycle mean is steady
        let period = 3.0;
        let per = (period / 0.1) as usize;
        let mean = |k: usize| tr.heading[k * per..(k + 1) * per].iter().sum::<f64>() / per as f64;
        assert!((mean(2) - mean(8)).abs() < 1e-9, "{} {}", mean(2), mean(8));
        // and the path is straight: lateral offset from the line through the
        // cycle-averaged positions stays far below the distance travelled
        assert!(end[1].abs() < 0.05 * end[0], "{end:?}");
    }
}

#[test]
fn curvature_bias_makes_the_snake_circle_tighter_as_it_grows() {
    let m = Model::new(SnakeModel::paper_simulation()).unwrap();
    let mut last_radius = f64::INFINITY;
    // the README's radii (Tests section: "radius 1.92, 0.96, 0.48, 0.24 m for biases
    // 0.5, 1, 2, 4 1/m"), each asserted to its stated precision (within 0.005 m)
    for (b, stated) in [(0.5, 1.92), (1.0, 0.96), (2.0, 0.48), (4.0, 0.24)] {
        let mut g = Serpentine::paper();
        g.bias = vec![b; 4];
        let tr = run(&m, Drive::Curvature(g.clone()), 30.0, 1e-3, Solver::Implicit, 0.1);
        let (rate, speed) = turn_rate_and_speed(&tr, 6.0);
        let radius = speed / rate;
        println!("bias {b}: turn rate {rate} rad/s, speed {speed} m/s, radius {radius} m");
        assert!(rate > 0.0, "a positive bias turns counter-clockwise");
        assert!(radius < 0.75 * last_radius, "radius {radius} after {last_radius}");
        assert!(
            (radius - stated).abs() < 0.005,
            "bias {b}: radius {radius:.4} m, the README states {stated} m"
        );
        last_radius = radius;
        // the mirror gait turns the other way at the same rate
        g.bias = vec![-b; 4];
        let tr2 = run(&m, Drive::Curvature(g), 30.0, 1e-3, Solver::Implicit, 0.1);
        let (rate2, _) = turn_rate_and_speed(&tr2, 6.0);
        assert!((rate + rate2).abs() < 1e-9 * rate.abs().max(1.0), "{rate} vs {rate2}");
    }
}

#[test]
fn isotropic_friction_gives_almost_no_locomotion() {
    let aniso = Model::new(SnakeModel::paper_simulation()).unwrap();
    let iso = model(|s| s.mu_t = s.mu_n);
    let d = |m: &Model| {
        let tr = run(
            m,
            Drive::Curvature(Serpentine::paper()),
            30.0,
            1e-3,
            Solver::Implicit,
            0.5,
        );
        let e = tr.com[tr.com.len() - 1];
        (e[0] * e[0] + e[1] * e[1]).sqrt()
    };
    let (da, di) = (d(&aniso), d(&iso));
    println!("anisotropic {da} m, isotropic {di} m");
    // README "Tests": "almost no motion with isotropic friction (4 % of the anisotropic
    // distance)", to its one digit
    assert!((di / da - 0.04).abs() < 0.005, "isotropic {di} vs anisotropic {da}");
}

#[test]
fn results_are_continuous_as_a_curvature_crosses_zero() {
    let m = Model::new(SnakeModel::paper_robot()).unwrap();
    let at = |b: f64| {
        let mut g = Serpentine::paper();
        g.bias = vec![b, 0.0, 0.0, 0.0];
        run(&m, Drive::Curvature(g), 5.0, 1e-2, TIGHT, 0.5)
    };
    let (a, b, c) = (at(0.0), at(1e-9), at(-1e-9));
    for k in 0..a.t.len() {
        for i in 0..2 {
            assert!((a.com[k][i] - b.com[k][i]).abs() < 1e-9);
            assert!((a.com[k][i] - c.com[k][i]).abs() < 1e-9);
        }
        assert!((a.heading[k] - b.heading[k]).abs() < 1e-8);
    }
}

#[test]
fn all_solvers_converge_to_the_same_trajectory() {
    let m = Model::new(SnakeModel::paper_robot()).unwrap();
    let mut g = Serpentine::paper();
    g.bias = vec![1.0, 0.0, -0.5, 0.5];
    let drive = Drive::Curvature(g);
    let reference = run(&m, drive.clone(), 5.0, 1e-2, TIGHT, 5.0);
    let err = |tr: &Trajectory| {
        let (a, b) = (tr.com[1], reference.com[1]);
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
    };
    // (solver, steps, expected order, the README's errors at the steps it states and its
    // observed order). README "Accuracy, measured by the tests": euler 0.1 ms 5.1e-6 m,
    // order 1.03; rk4 25 us 6.5e-12 m, order 3.97; implicit 1 ms / 0.5 ms / 0.25 ms
    // 5.0e-5 / 1.6e-5 / 4.7e-6 m, order 1.80: each error to 5 % (its two digits), each
    // order to 0.01
    for (solver, steps, expected, stated, stated_order) in [
        (Solver::Euler, [4e-4, 2e-4, 1e-4], 1.0, vec![(2, 5.1e-6)], 1.03),
        (Solver::Rk4, [1e-4, 5e-5, 2.5e-5], 4.0, vec![(2, 6.5e-12)], 3.97),
        (
            Solver::Implicit,
            [1e-3, 5e-4, 2.5e-4],
            2.0,
            vec![(0, 5.0e-5), (1, 1.6e-5), (2, 4.7e-6)],
            1.80,
        ),
    ] {
        let e: Vec<f64> = steps
            .iter()
            .map(|&dt| err(&run(&m, drive.clone(), 5.0, dt, solver, 5.0)))
            .collect();
        let order = (e[1] / e[2]).log2();
        println!("{}: CoM errors {e:?} -> observed order {order:.2}", solver.name());
        assert!(e[2] < e[1] && e[1] < e[0], "{}: {e:?}", solver.name());
        assert!((order - expected).abs() < 0.5, "{}: order {order}", solver.name());
        for (k, err) in stated {
            assert!(
                (e[k] / err - 1.0).abs() < 0.05,
                "{}: error {:e} at {} s, the README states {err:e}",
                solver.name(),
                e[k],
                steps[k]
            );
        }
        assert!(
            (order - stated_order).abs() < 0.01,
            "{}: order {order:.3}, the README states {stated_order}",
            solver.name()
        );
    }
    let e: Vec<f64> = [1e-6, 1e-8]
        .iter()
        .map(|&rtol| {
            err(&run(
                &m,
                drive.clone(),
                5.0,
                1e-2,
                Solver::Dopri5 {
                    rtol,
                    atol: rtol * 1e-3,
                },
                5.0,
            ))
        })
        .collect();
    println!("dopri5: CoM errors at rtol 1e-6, 1e-8: {e:?}");
    assert!(e[1] < e[0] && e[1] < 1e-7, "{e:?}");
}

#[test]
fn implicit_solver_is_stable_at_large_steps_where_explicit_ones_chatter() {
    let m = Model::new(SnakeModel::paper_simulation()).unwrap();
    let drive = Drive::Curvature(Serpentine::paper());
    let reference = run(&m, drive.clone(), 10.0, 1e-2, TIGHT, 0.1);
    let ke_ref = reference.kinetic_energy.iter().fold(0.0f64, |a, &b| a.max(b));
    let end = |tr: &Trajectory| tr.com[tr.com.len() - 1];
    let dist = |a: [f64; 2], b: [f64; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
    let travelled = dist(end(&reference), [0.0, 0.0]);
    // README "Accuracy": "paper_simulation, 10 s, large steps | implicit 20 ms / 50 ms |
    // 0.14 / 0.11 mm of 316 mm" (each to 0.01 mm, the distance to 1 mm), and "chatter
    // ... with up to 45 times the true kinetic energy" (the largest explicit run's, to 1)
    assert!(
        (travelled - 0.316).abs() < 1e-3,
        "{travelled} m, the README states 316 mm"
    );
    let mut ke_ratio = 0.0f64;
    for (dt, stated) in [(2e-2, 0.14e-3), (5e-2, 0.11e-3)] {
        let tr = run(&m, drive.clone(), 10.0, dt, Solver::Implicit, 0.1);
        let e = dist(end(&tr), end(&reference));
        let ke = tr.kinetic_energy.iter().fold(0.0f64, |a, &b| a.max(b));
        println!("implicit dt={dt}: CoM error {e:e} m of {travelled} m, max KE {ke:e} (reference {ke_ref:e})");
        assert!(
            (e - stated).abs() < 0.01e-3,
            "{e} m at {dt} s, the README states {stated} m"
        );
        assert!(ke < 1.01 * ke_ref);
        for solver in [Solver::Euler, Solver::Rk4] {
            let tr = run(&m, drive.clone(), 10.0, dt, solver, 0.1);
            let e = dist(end(&tr), end(&reference));
            let ke = tr.kinetic_energy.iter().fold(0.0f64, |a, &b| a.max(b));
            println!("{} dt={dt}: CoM error {e} m, max KE {ke:e}", solver.name());
            ke_ratio = ke_ratio.max(ke / ke_ref);
            assert!(
                e > 0.3 * travelled,
                "{} is not expected to be accurate at {dt}",
                solver.name()
            );
        }
    }
    assert!(
        (ke_ratio - 45.0).abs() < 1.0,
        "explicit solvers reach {ke_ratio:.2} times the true kinetic energy, the README states 45"
    );
}

#[test]
fn explicit_solvers_refuse_the_set_valued_coulomb_law() {
    let m = model(|s| s.friction = FrictionLaw::Coulomb);
    for solver in [Solver::Euler, Solver::Rk4, Solver::Dopri5 { rtol: 1e-6, atol: 1e-9 }] {
        let err = rollout(
            &m,
            Drive::Curvature(Serpentine::paper()),
            &RolloutOptions {
                duration: 1.0,
                dt: 1e-3,
                solver,
                record_dt: 0.1,
            },
        )
        .unwrap_err();
        assert!(matches!(err, SnakeError::Unsupported(_)));
        assert!(err.to_string().contains("implicit"), "{err}");
    }
}

#[test]
fn rollouts_are_deterministic() {
    let m = Model::new(SnakeModel::paper_robot()).unwrap();
    for (solver, dt) in all_solvers() {
        let a = run(
            &m,
            Drive::SquareWave(SquareWaveValves::new(0.7, 4.0)),
            2.0,
            dt.max(1e-4),
            solver,
            0.1,
        );
        let b = run(
            &m,
            Drive::SquareWave(SquareWaveValves::new(0.7, 4.0)),
            2.0,
            dt.max(1e-4),
            solver,
            0.1,
        );
        assert_eq!(a, b, "{}", solver.name());
    }
}

#[test]
fn bad_options_are_rejected_with_the_argument_named() {
    let m = Model::new(SnakeModel::paper_simulation()).unwrap();
    let base = RolloutOptions {
        duration: 1.0,
        dt: 1e-3,
        solver: Solver::Rk4,
        record_dt: 0.1,
    };
    for (field, o) in [
        ("duration", RolloutOptions { duration: -1.0, ..base }),
        ("dt", RolloutOptions { dt: 0.0, ..base }),
        ("dt", RolloutOptions { dt: f64::NAN, ..base }),
        ("record_dt", RolloutOptions { record_dt: 0.0, ..base }),
    ] {
        let e = rollout(&m, Drive::Curvature(Serpentine::paper()), &o).unwrap_err();
        assert!(
            matches!(&e, SnakeError::InvalidParameter { field: f, .. } if f == field),
            "{e}"
        );
    }
    let mut g = Serpentine::paper();
    g.amplitude = 1e4;
    let e = rollout(&m, Drive::Curvature(g), &base).unwrap_err();
    assert!(e.to_string().contains("amplitude"), "{e}");
    let e = rollout(&m, Drive::SquareWave(SquareWaveValves::new(0.5, 50.0)), &base).unwrap_err();
    assert!(e.to_string().contains("pressure"), "{e}");
}

/// CoM speed (m/s) of the square-wave valve gait, measured after the start-up.
fn valve_speed(m: &Model, frequency: f64, pressure: f64) -> f64 {
    let tr = run(
        m,
        Drive::SquareWave(SquareWaveValves::new(frequency, pressure)),
        30.0,
        2e-3,
        Solver::Implicit,
        0.5,
    );
    let (_, speed) = turn_rate_and_speed(&tr, 10.0);
    speed
}

#[test]
fn valve_gait_has_an_optimal_frequency_and_saturates_with_pressure() {
    // the two observations of the paper's Fig. 17
    let m = Model::new(SnakeModel::paper_simulation()).unwrap();
    let freqs: Vec<f64> = (0..10).map(|i| 0.16 + (1.5 - 0.16) * i as f64 / 9.0).collect();
    let speeds: Vec<f64> = freqs.iter().map(|&f| valve_speed(&m, f, 3.75)).collect();
    let (i_best, &best) = speeds.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).unwrap();
    println!(
        "3.75 psi: {:?} mm/s, best at {} Hz",
        speeds.iter().map(|v| v * 1e3).collect::<Vec<_>>(),
        freqs[i_best]
    );
    assert!(i_best > 0 && i_best < freqs.len() - 1, "the optimum must be interior");
    assert!(best > 1.5 * speeds[0] && best > 1.5 * speeds[freqs.len() - 1]);
    let f_best = freqs[i_best];
    let by_p: Vec<f64> = [3.125, 3.75, 4.375, 5.0]
        .iter()
        .map(|&p| valve_speed(&m, f_best, p))
        .collect();
    println!(
        "at {f_best} Hz, 3.125..5 psi: {:?} mm/s",
        by_p.iter().map(|v| v * 1e3).collect::<Vec<_>>()
    );
    for w in by_p.windows(2) {
        assert!(w[1] > w[0], "speed rises with pressure: {by_p:?}");
    }
    let gains: Vec<f64> = by_p.windows(2).map(|w| w[1] - w[0]).collect();
    assert!(gains[2] < gains[0], "and saturates: {gains:?}");
}

#[test]
fn coulomb_stick_is_exact_a_sliding_snake_stops_dead() {
    use softsnake::Simulator;
    // a straight snake (no gait motion) launched along its axis at 5 cm/s:
    // tangential Coulomb friction decelerates it at mu_t g and it stops for good
    let mut spec = SnakeModel::paper_simulation();
    spec.friction = FrictionLaw::Coulomb;
    let m = Model::new(spec.clone()).unwrap();
    let mut sim = Simulator::new(m.clone(), Drive::Curvature(Serpentine::new(0.0, 1.0)), Solver::Implicit).unwrap();
    sim.set_velocity([0.05, 0.0], 0.0).unwrap();
    let mut stopped_at = None;
    for k in 1..=200 {
        sim.advance(k as f64 * 1e-3, 1e-3).unwrap();
        let y = sim.state();
        if stopped_at.is_none() && y[3] == 0.0 && y[4] == 0.0 && y[5] == 0.0 {
            stopped_at = Some((k as f64 * 1e-3, y[0]));
        }
        if let Some((_, x)) = stopped_at {
            assert_eq!((y[3], y[4], y[5]), (0.0, 0.0, 0.0), "velocity exactly zero once stuck");
            assert_eq!(y[0], x, "no creep");
        }
    }
    let (t_stop, x_stop) = stopped_at.expect("the snake must stop");
    let decel = spec.mu_t * spec.gravity;
    println!(
        "stopped at t = {t_stop} s after {x_stop} m (exact: {} s, {} m)",
        0.05 / decel,
        0.05 * 0.05 / (2.0 * decel)
    );
    assert!((t_stop - 0.05 / decel).abs() < 2e-3);
    assert!((x_stop - 0.05 * 0.05 / (2.0 * decel)).abs() < 5e-5);
    assert_eq!(sim.uncertified_contact_steps(), 0);
    // the tanh law never stops exactly: it creeps
    let mut spec_t = spec.clone();
    spec_t.friction = FrictionLaw::Tanh;
    let mut sim = Simulator::new(
        Model::new(spec_t).unwrap(),
        Drive::Curvature(Serpentine::new(0.0, 1.0)),
        Solver::Implicit,
    )
    .unwrap();
    sim.set_velocity([0.05, 0.0], 0.0).unwrap();
    sim.advance(0.2, 1e-3).unwrap();
    assert!(sim.state()[3] > 0.0);
}

#[test]
fn coulomb_gait_is_certified_and_the_tanh_law_converges_to_it() {
    let coulomb = model(|s| s.friction = FrictionLaw::Coulomb);
    let tr = run(
        &coulomb,
        Drive::Curvature(Serpentine::paper()),
        10.0,
        1e-3,
        Solver::Implicit,
        10.0,
    );
    assert_eq!(tr.contact_uncertified, 0, "every Coulomb step certified exact");
    let end = tr.com[1];
    let mut last = f64::INFINITY;
    let travelled = (end[0] * end[0] + end[1] * end[1]).sqrt();
    // README "Solvers": "after 10 s of the paper's gait the tanh law is 7.4 %, 0.7 % and
    // 0.05 % of the distance away from exact Coulomb at eps = 1e-3, 1e-4, 1e-5 m/s", each
    // to its last digit
    for (eps, stated, within) in [(1e-3, 7.4, 0.1), (1e-4, 0.7, 0.05), (1e-5, 0.05, 0.005)] {
        let m = model(|s| s.friction_eps = eps);
        let t = run(
            &m,
            Drive::Curvature(Serpentine::paper()),
            10.0,
            1e-3,
            Solver::Implicit,
            10.0,
        );
        let e = ((t.com[1][0] - end[0]).powi(2) + (t.com[1][1] - end[1]).powi(2)).sqrt();
        println!("tanh eps = {eps}: CoM {:?} vs coulomb {end:?}: {e:e} m", t.com[1]);
        assert!(e < last, "the regularisation error shrinks with eps");
        let percent = 100.0 * e / travelled;
        assert!(
            (percent - stated).abs() < within,
            "eps {eps}: {percent:.3} % of the distance, the README states {stated} %"
        );
        last = e;
    }
    assert!(last < 1e-3 * travelled, "{last}");
}

/// The CoM error after 30 s (m) of the rollout defaults (implicit, dt = 1 ms) in the
/// four scenarios of the work-precision benchmark (benchmarks/work_precision.py) and
/// the valve gait at the paper's gait frequency, each against a converged reference of
/// the same friction law: dopri5 at rtol 1e-10 for tanh, the implicit solver at 10 us
/// for exact Coulomb (the benchmark's references). The scenarios run in parallel.
fn default_step_errors(law: FrictionLaw) -> Vec<(&'static str, f64, f64)> {
    let with_law = |mut s: SnakeModel| {
        s.friction = law;
        Model::new(s).unwrap()
    };
    let sim = with_law(SnakeModel::paper_simulation());
    let robot = with_law(SnakeModel::paper_robot());
    let mut circling = Serpentine::paper();
    circling.bias = vec![2.0; 4];
    let scenarios = [
        ("straight", &sim, Drive::Curvature(Serpentine::paper())),
        ("circling", &sim, Drive::Curvature(circling)),
        ("complete", &robot, Drive::Curvature(Serpentine::paper())),
        (
            "valves 1.5 Hz",
            &sim,
            Drive::SquareWave(SquareWaveValves::new(1.5, 5.0)),
        ),
        (
            "valves 1/3 Hz",
            &sim,
            Drive::SquareWave(SquareWaveValves::new(1.0 / 3.0, 3.75)),
        ),
    ];
    std::thread::scope(|scope| {
        let jobs: Vec<_> = scenarios
            .iter()
            .map(|(name, m, drive)| {
                scope.spawn(move || {
                    let reference = match law {
                        FrictionLaw::Tanh => run(m, drive.clone(), 30.0, 1e-2, TIGHT, 30.0),
                        FrictionLaw::Coulomb => run(m, drive.clone(), 30.0, 1e-5, Solver::Implicit, 30.0),
                    };
                    let tr = run(m, drive.clone(), 30.0, 1e-3, Solver::Implicit, 30.0);
                    let (a, b) = (tr.com[1], reference.com[1]);
                    let e = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
                    let dist = (b[0] * b[0] + b[1] * b[1]).sqrt();
                    println!(
                        "{law:?} {name}: CoM error after 30 s {:.4} mm of {:.1} mm",
                        e * 1e3,
                        dist * 1e3
                    );
                    (*name, e, dist)
                })
            })
            .collect();
        jobs.into_iter().map(|j| j.join().unwrap()).collect()
    })
}

/// The largest error and its scenario.
fn largest(errors: &[(&'static str, f64, f64)]) -> (&'static str, f64) {
    errors
        .iter()
        .map(|&(name, e, _)| (name, e))
        .fold(("", 0.0), |w, x| if x.1 > w.1 { x } else { w })
}

#[test]
fn default_solver_and_step_are_within_a_millimetre_after_30_s() {
    // the README's claim for the rollout defaults: within 1 mm after 30 s in every
    // scenario with both friction laws, "largest error 0.38 mm with tanh, 0.89 mm with
    // exact Coulomb, both the complete model" (README "Choosing the step",
    // docs/benchmarks.md): each largest error asserted to its stated two digits
    // (within 0.01 mm)
    // and the accuracy table's rows of the defaults with tanh: "Eq. 21 gait | 0.034 mm of
    // 951 mm", "valves 1/3 Hz, 3.75 psi | 0.0085 mm of 759 mm", "valves 1.5 Hz, 5 psi |
    // 0.0003 mm", each error to its last digit and each distance to 1 mm
    let tanh_rows = [
        ("straight", 0.034e-3, 0.001e-3, Some(0.951)),
        ("valves 1/3 Hz", 0.0085e-3, 0.0001e-3, Some(0.759)),
        ("valves 1.5 Hz", 0.0003e-3, 0.0001e-3, None),
    ];
    for (law, stated) in [(FrictionLaw::Tanh, 0.38e-3), (FrictionLaw::Coulomb, 0.89e-3)] {
        let errors = default_step_errors(law);
        for (name, e, _) in &errors {
            assert!(*e < 1e-3, "{law:?} {name}: {e}");
        }
        if law == FrictionLaw::Tanh {
            for (row, err, within, distance) in tanh_rows {
                let &(_, e, d) = errors.iter().find(|x| x.0 == row).unwrap();
                assert!((e - err).abs() < within, "{row}: {e} m, the README states {err} m");
                if let Some(distance) = distance {
                    assert!(
                        (d - distance).abs() < 1e-3,
                        "{row}: {d} m, the README states {distance} m"
                    );
                }
            }
        }
        let (name, worst) = largest(&errors);
        assert_eq!(
            name, "complete",
            "{law:?}: the largest error is the complete model's: {errors:?}"
        );
        assert!(
            (worst - stated).abs() < 0.01e-3,
            "{law:?}: largest error {:.4} mm, the README states {:.2} mm",
            worst * 1e3,
            stated * 1e3
        );
    }
}

#[test]
fn a_non_finite_state_is_reported_not_propagated() {
    use softsnake::Simulator;
    let m = Model::new(SnakeModel::paper_simulation()).unwrap();
    for solver in [
        Solver::Euler,
        Solver::Rk4,
        Solver::Dopri5 { rtol: 1e-6, atol: 1e-9 },
        Solver::Implicit,
    ] {
        let mut sim = Simulator::new(m.clone(), Drive::Curvature(Serpentine::paper()), solver).unwrap();
        sim.advance(0.1, 1e-3).unwrap();
        sim.poke_state(4, f64::NAN);
        let e = sim.advance(0.2, 1e-3).unwrap_err();
        assert!(matches!(e, SnakeError::NonFinite { .. }), "{}: {e}", solver.name());
        assert!(e.to_string().contains("non-finite"), "{e}");
    }
}
