//! The pieces system identification stands on: a valve schedule replays a known
//! valve sequence exactly, and a batch of candidate models equals one rollout at
//! a time.

use softsnake::{
    rollout, rollout_models, Drive, Model, RolloutOptions, SnakeModel, Solver, SquareWaveValves, ValveSchedule,
};

/// The square-wave gait written out as a schedule of its switching times.
fn schedule_of(g: &SquareWaveValves, n_links: usize, duration: f64) -> ValveSchedule {
    let n_valves = 2 * (n_links - 1);
    let (mut times, mut valves, mut pressure) = (vec![0.0], Vec::new(), Vec::new());
    let mut row = vec![0.0; n_valves];
    loop {
        let t = *times.last().unwrap();
        let next = g.next_switch(n_links, t);
        g.valves_at(n_links, 0.5 * (t + next.min(duration + 1.0)), &mut row);
        valves.extend_from_slice(&row);
        pressure.push(g.pressure);
        if next > duration {
            break;
        }
        times.push(next);
    }
    ValveSchedule {
        times,
        valves,
        pressure,
    }
}

fn opts(duration: f64) -> RolloutOptions {
    RolloutOptions {
        duration,
        dt: 5e-3,
        solver: Solver::Implicit,
        record_dt: 1.0 / 15.0,
    }
}

/// The curvatures agree to round-off; the CoM to a few hundredths of a millimetre:
/// where a switch falls within an ulp of a record time, one of the two takes an
/// extra step of 1e-16 s, which restarts the implicit solver's two-step history.
#[test]
fn a_schedule_of_the_square_wave_replays_it() {
    let model = Model::new(SnakeModel::paper_robot()).unwrap();
    let g = SquareWaveValves::new(0.6, 3.75);
    let o = opts(8.0);
    let a = rollout(&model, Drive::SquareWave(g.clone()), &o).unwrap();
    let b = rollout(&model, Drive::Schedule(schedule_of(&g, 5, 8.0)), &o).unwrap();
    assert!(a.com.last().unwrap()[0].abs() > 0.05, "the gait moves the snake");
    for (x, y) in a.kappa.iter().zip(&b.kappa) {
        assert!((x - y).abs() < 1e-9, "{x} {y}");
    }
    for (p, q) in a.com.iter().zip(&b.com) {
        assert!((p[0] - q[0]).hypot(p[1] - q[1]) < 1e-4, "{p:?} {q:?}");
    }
}

#[test]
fn a_schedule_with_pressure_steps_moves_the_actuators_to_each_level() {
    let model = Model::new(SnakeModel::paper_robot()).unwrap();
    // segment 0's right chamber at 2 psi from 0.5 s, at 5 psi from 3 s
    let mut valves = vec![0.0; 16];
    valves[1] = 1.0;
    valves[9] = 1.0;
    let s = ValveSchedule {
        times: vec![0.5, 3.0],
        valves,
        pressure: vec![2.0, 5.0],
    };
    let tr = rollout(&model, Drive::Schedule(s), &opts(6.0)).unwrap();
    let kappa_at = |t: f64| tr.kappa[4 * ((t * 15.0).round() as usize)];
    let a = &model.spec().actuator;
    assert!(kappa_at(0.4).abs() < 1e-12, "vented before the first row");
    assert!(
        (kappa_at(2.9) - a.kappa_sat(2.0)).abs() < 0.05 * a.kappa_sat(2.0),
        "{}",
        kappa_at(2.9)
    );
    assert!(
        (kappa_at(6.0) - a.kappa_sat(5.0)).abs() < 0.05 * a.kappa_sat(5.0),
        "{}",
        kappa_at(6.0)
    );
}

#[test]
fn a_bad_schedule_is_refused_by_name() {
    let model = Model::new(SnakeModel::paper_robot()).unwrap();
    let s = ValveSchedule {
        times: vec![0.0, 1.0],
        valves: vec![0.0; 15],
        pressure: vec![3.0, 3.0],
    };
    let err = rollout(&model, Drive::Schedule(s), &opts(1.0)).unwrap_err().to_string();
    assert!(err.contains("valves"), "{err}");
}

#[test]
fn a_batch_of_models_equals_one_rollout_at_a_time() {
    let base = SnakeModel::paper_robot();
    let models: Vec<Model> = (0..5)
        .map(|i| {
            let mut m = base.clone();
            m.mu_n = 0.5 + 0.05 * i as f64;
            m.actuator.tau1 = 0.1 + 0.01 * i as f64;
            m.segments.offset = vec![0.3 * i as f64, 0.0, -0.2, 0.1];
            Model::new(m).unwrap()
        })
        .collect();
    let drive = Drive::SquareWave(SquareWaveValves::new(0.5, 4.0));
    let o = opts(5.0);
    let one: Vec<_> = models.iter().map(|m| rollout(m, drive.clone(), &o).unwrap()).collect();
    for threads in [Some(1), Some(2), None] {
        let batch = rollout_models(&models, &drive, &o, threads).unwrap();
        for (a, b) in one.iter().zip(batch) {
            assert_eq!(*a, b.unwrap(), "threads {threads:?}");
        }
    }
    assert_ne!(one[0].com, one[1].com, "different models move differently");
    assert!(rollout_models(&models, &drive, &o, Some(0)).is_err());
}
