//! The periodic steady state of a periodic gait (src/periodic.rs) against long
//! rollouts of the same solver and step, and the regularity of long rollouts
//! whose records fall on valve switches.

use softsnake::{
    periodic_gait, periodic_many, rollout, Drive, Model, PeriodicOptions, RolloutOptions, Serpentine, SnakeModel,
    Solver, SquareWaveValves,
};

fn nominal() -> Model {
    Model::new(SnakeModel::paper_simulation()).unwrap()
}

/// CoM displacements over each period of a rollout recorded once per period.
fn period_displacements(model: &Model, drive: Drive, period: f64, duration: f64, dt: f64) -> Vec<[f64; 2]> {
    // whole periods only: a rollout ends exactly at its duration, with a shorter last
    // record interval when the duration is no whole number of periods
    let opts = RolloutOptions {
        duration: (duration / period).floor() * period,
        dt,
        solver: Solver::Implicit,
        record_dt: period,
    };
    let tr = rollout(model, drive, &opts).unwrap();
    tr.com
        .windows(2)
        .map(|w| [w[1][0] - w[0][0], w[1][1] - w[0][1]])
        .collect()
}

fn opts(dt: f64, tol: f64) -> PeriodicOptions {
    PeriodicOptions {
        dt,
        solver: Solver::Implicit,
        tol,
        max_duration: 60.0,
    }
}

#[test]
fn periodic_speed_equals_the_last_period_of_a_long_rollout() {
    let m = nominal();
    for (drive, period) in [
        (Drive::SquareWave(SquareWaveValves::new(0.7, 3.75)), 1.0 / 0.7),
        (Drive::SquareWave(SquareWaveValves::new(1.3, 5.0)), 1.0 / 1.3),
        (
            Drive::Curvature(Serpentine::paper()),
            std::f64::consts::TAU / Serpentine::paper().omega,
        ),
    ] {
        let p = periodic_gait(&m, drive.clone(), &opts(5e-3, 1e-9)).unwrap();
        assert!(p.converged, "{drive:?}: residual {}", p.residual);
        assert!((p.period - period).abs() < 1e-12);
        assert!(p.duration < 30.0, "{drive:?}: {} s", p.duration);
        let d = period_displacements(&m, drive.clone(), period, 30.0, 5e-3);
        let last = d[d.len() - 1];
        let speed = last[0].hypot(last[1]) / period;
        assert!(
            (p.speed / speed - 1.0).abs() < 1e-6,
            "{drive:?}: periodic {} vs rollout {} m/s",
            p.speed,
            speed
        );
        assert!(p.speed > 1e-3, "{drive:?}: {} m/s", p.speed);
    }
}

#[test]
fn records_on_valve_switches_leave_the_periodic_motion_periodic() {
    // Records once per period fall on the head segment's valve switches. A step of
    // round-off length there used to restart the two-step formula at irregular
    // periods and kick the heading: per-period speeds that jumped by 0.3 %.
    let m = nominal();
    let (f, p) = (0.16 + 35.0 * (1.5 - 0.16) / 55.0, 3.125 + 24.0 * (5.0 - 3.125) / 30.0);
    let d = period_displacements(&m, Drive::SquareWave(SquareWaveValves::new(f, p)), 1.0 / f, 40.0, 5e-3);
    let speeds: Vec<f64> = d.iter().map(|v| v[0].hypot(v[1]) * f).collect();
    let tail = &speeds[20..];
    let (lo, hi) = tail
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &s| (a.min(s), b.max(s)));
    assert!(
        hi / lo - 1.0 < 1e-7,
        "per-period speeds vary by {:e}: {tail:?}",
        hi / lo - 1.0
    );
}

#[test]
fn a_circling_snake_turns_by_the_same_angle_every_period() {
    let mut spec = SnakeModel::paper_simulation();
    spec.segments.offset = vec![2.0, 2.0, 2.0, 2.0];
    let m = Model::new(spec).unwrap();
    let drive = Drive::SquareWave(SquareWaveValves::new(0.7, 3.75));
    let p = periodic_gait(&m, drive.clone(), &opts(5e-3, 1e-9)).unwrap();
    assert!(p.converged);
    assert!(p.rotation > 0.01, "rotation per period {} rad", p.rotation);
    // the same turn and displacement in a long rollout, over a period that ends at
    // the same phase (the check phases are the valve switches, multiples of T / 10)
    let o = RolloutOptions {
        duration: 30.0,
        dt: 5e-3,
        solver: Solver::Implicit,
        record_dt: p.period / 10.0,
    };
    let tr = rollout(&m, drive, &o).unwrap();
    let phase = (p.duration / p.period * 10.0).round() as usize % 10;
    let k = (tr.t.len() - 1 - phase) / 10 * 10 + phase;
    assert!((tr.t[k] / p.period * 10.0 - k as f64).abs() < 1e-9);
    let turn = tr.heading[k] - tr.heading[k - 10];
    assert!((p.rotation / turn - 1.0).abs() < 1e-6, "{} vs {}", p.rotation, turn);
    let d = [tr.com[k][0] - tr.com[k - 10][0], tr.com[k][1] - tr.com[k - 10][1]];
    let (s, c) = tr.heading[k - 10].sin_cos();
    let body = [c * d[0] + s * d[1], -s * d[0] + c * d[1]];
    for (a, b) in p.displacement_body.iter().zip(body) {
        assert!((a - b).abs() < 1e-6 * p.speed * p.period, "{a} vs {b}");
    }
}

#[test]
fn periodic_many_is_bit_identical_for_any_thread_count() {
    let m = nominal();
    let drives: Vec<Drive> = [0.3, 0.7, 1.1, 1.5]
        .iter()
        .flat_map(|&f| [3.2, 4.6].map(|p| Drive::SquareWave(SquareWaveValves::new(f, p))))
        .collect();
    let o = opts(1e-2, 1e-6);
    let one: Vec<_> = drives
        .iter()
        .map(|d| periodic_gait(&m, d.clone(), &o).unwrap())
        .collect();
    for threads in [1, 2, 3] {
        let many: Vec<_> = periodic_many(&m, drives.clone(), &o, Some(threads))
            .unwrap()
            .into_iter()
            .map(|r| r.unwrap())
            .collect();
        assert_eq!(many, one, "{threads} threads");
    }
}

#[test]
fn bad_input_names_what_is_wrong() {
    let m = nominal();
    let drive = Drive::SquareWave(SquareWaveValves::new(0.7, 3.75));
    for (o, field) in [
        (
            PeriodicOptions {
                tol: 0.0,
                ..opts(5e-3, 1e-7)
            },
            "tol",
        ),
        (
            PeriodicOptions {
                tol: 0.5,
                ..opts(5e-3, 1e-7)
            },
            "tol",
        ),
        (
            PeriodicOptions {
                dt: -1.0,
                ..opts(5e-3, 1e-7)
            },
            "dt",
        ),
        (
            PeriodicOptions {
                max_duration: f64::NAN,
                ..opts(5e-3, 1e-7)
            },
            "max_duration",
        ),
    ] {
        let e = periodic_gait(&m, drive.clone(), &o).unwrap_err().to_string();
        assert!(e.contains(field), "{e}");
    }
    let e = periodic_gait(&m, Drive::HeldValves { pressure: 3.0 }, &opts(5e-3, 1e-7))
        .unwrap_err()
        .to_string();
    assert!(e.contains("gait") && e.contains("periodic"), "{e}");
    let e = periodic_gait(
        &m,
        drive.clone(),
        &PeriodicOptions {
            max_duration: 1.0,
            ..opts(5e-3, 1e-7)
        },
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("max_duration"), "{e}");
    // too short to settle from rest (an explicit solver starts there): the last
    // period's motion, flagged as not converged
    let p = periodic_gait(
        &m,
        drive,
        &PeriodicOptions {
            dt: 5e-4,
            solver: Solver::Rk4,
            tol: 1e-9,
            max_duration: 3.0,
        },
    )
    .unwrap();
    assert!(!p.converged && p.residual > 1e-9 && p.duration <= 3.0, "{p:?}");
    assert!(p.speed > 0.0 && p.steps > 0);
}

#[test]
fn the_actuator_start_is_on_the_actuators_periodic_orbit() {
    // per-segment time constants, gains and asymmetry: the fixed point is per segment
    let mut spec = SnakeModel::paper_simulation();
    spec.segments.tau1_scale = vec![0.7, 1.0, 1.3, 2.0];
    spec.segments.tau2_scale = vec![1.5, 0.8, 1.0, 3.0];
    spec.segments.gain = vec![1.0, 0.9, 1.1, 1.0];
    spec.segments.asymmetry = vec![0.0, 0.1, -0.2, 0.05];
    let m = Model::new(spec).unwrap();
    for f in [0.16, 0.7, 1.5] {
        let mut sim = softsnake::Simulator::new(
            m.clone(),
            Drive::SquareWave(SquareWaveValves::new(f, 4.2)),
            Solver::Implicit,
        )
        .unwrap();
        softsnake::sim::periodic::start_on_actuator_orbit(&mut sim, 1.0 / f, 5e-3).unwrap();
        let start = sim.actuator_state().to_vec();
        assert!(start.iter().any(|&x| x != 0.0));
        for k in 1..=3 {
            sim.advance_actuators(k as f64 / f, 5e-3).unwrap();
            for (i, (a, b)) in sim.actuator_state().iter().zip(&start).enumerate() {
                assert!(
                    (a - b).abs() <= 1e-12 * (1.0 + b.abs()),
                    "{f} Hz, period {k}, state {i}: {a} vs {b}"
                );
            }
        }
        // the body did not move
        assert!(sim.state()[..6].iter().all(|&x| x == 0.0));
    }
}
