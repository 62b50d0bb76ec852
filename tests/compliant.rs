//! The compliant actuator (docs/model.md section 8): segments whose curvature is a
//! degree of freedom driven by the pressure moment, the elastomer's stiffness and
//! damping and the loads of the body. Its limit, statics, energy balance,
//! momentum, continuity, and the inputs it refuses.

use softsnake::model::actuator::compliant_moments;
use softsnake::solver::dynamics::elastic_energy;
use softsnake::{
    ActuatorKind, Drive, FrictionLaw, Model, Simulator, SnakeError, SnakeModel, Solver, SquareWaveValves, Trajectory,
};

mod common;
use common::{run, TIGHT};

fn compliant(f: impl FnOnce(&mut SnakeModel)) -> Model {
    let mut s = SnakeModel::paper_robot();
    s.actuator.kind = ActuatorKind::Compliant;
    f(&mut s);
    Model::new(s).unwrap()
}

fn gait() -> Drive {
    Drive::SquareWave(SquareWaveValves::new(0.5, 3.75))
}

/// Largest difference of the curvatures (1/m) and of the CoM (m) between two
/// trajectories with the same records.
fn distance(a: &Trajectory, b: &Trajectory) -> (f64, f64) {
    let dk = a
        .kappa
        .iter()
        .zip(&b.kappa)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    let dp = a
        .com
        .iter()
        .zip(&b.com)
        .map(|(x, y)| (x[0] - y[0]).hypot(x[1] - y[1]))
        .fold(0.0, f64::max);
    (dk, dp)
}

#[test]
fn the_stiff_limit_is_the_kinematic_model_at_first_order() {
    // EI -> s EI with the damping (EI tau2) and the pressure moment (EI kappa_ss)
    // scaled with it: the loads (friction, link inertia) bend a segment by
    // O(1 / s), and curvatures and CoM path converge to the kinematic model's
    let kinematic = Model::new(SnakeModel::paper_robot()).unwrap();
    let reference = run(&kinematic, gait(), 3.0, 1e-2, TIGHT, 0.05);
    let scales = [16.0, 64.0, 256.0];
    let mut errors = Vec::new();
    for s in scales {
        let m = compliant(|m| m.actuator.bending_stiffness *= s);
        let tr = run(&m, gait(), 3.0, 1e-2, TIGHT, 0.05);
        let (dk, dp) = distance(&tr, &reference);
        println!("EI x {s}: max |kappa - kappa_kin| = {dk:.3e} 1/m, max |p - p_kin| = {dp:.3e} m");
        errors.push((dk, dp));
    }
    // observed orders between consecutive scales (docs/model.md section 8.5:
    // curvature 1.00 and 1.00, CoM 0.88 and 0.97: the CoM path reaches its
    // asymptotic order later)
    let orders: Vec<(f64, f64)> = errors
        .windows(2)
        .map(|w| ((w[0].0 / w[1].0).log(4.0), (w[0].1 / w[1].1).log(4.0)))
        .collect();
    println!("observed orders (curvature, CoM): {orders:.3?}");
    for (&(order_k, order_p), stated) in orders.iter().zip([0.88, 0.97]) {
        assert!((order_k - 1.0).abs() < 0.005, "curvature order {order_k}");
        assert!((order_p - stated).abs() < 0.005, "CoM order {order_p}");
    }
    // the paper's floor loads the segments of the nominal snake: its amplitude
    // is not the kinematic one
    let nominal = run(&compliant(|_| ()), gait(), 3.0, 1e-2, TIGHT, 0.05);
    let (dk, _) = distance(&nominal, &reference);
    assert!(dk > 1.0, "{dk}");
}

/// A frictionless snake on held valves under constant link moments, run until
/// it is at rest; returns its curvatures.
fn settled_curvatures(m: &Model, valves: &[f64], pressure: f64, moments: &[f64]) -> Vec<f64> {
    let mut sim = Simulator::new(m.clone(), Drive::HeldValves { pressure }, TIGHT).unwrap();
    sim.set_valves(valves).unwrap();
    sim.set_link_moments(moments).unwrap();
    sim.advance(12.0, 1e-2).unwrap();
    let o = sim.observe_state();
    assert!(o.kappa_dot.iter().all(|k| k.abs() < 1e-9), "{:?}", o.kappa_dot);
    o.kappa.to_vec()
}

#[test]
fn a_segment_under_an_end_moment_bends_by_the_analytic_amount() {
    // a couple M across one segment (M on the link at its head end, -M at its
    // tail end: the end moment and its clamp's reaction) bends it to
    // b + (a(dp) + M) / EI; the other segments stay at their rest curvature
    let (gain, offset, scale) = ([0.9, 1.1, 1.0, 0.95], [0.5, -0.3, 0.2, 0.0], [1.0, 0.7, 1.3, 1.0]);
    let m = compliant(|m| {
        m.mu_t = 0.0;
        m.mu_n = 0.0;
        m.segments.gain = gain.to_vec();
        m.segments.offset = offset.to_vec();
        m.segments.stiffness_scale = scale.to_vec();
    });
    let a = &m.spec().actuator;
    let p = 3.0;
    let moment = 4e-3; // N m
    for seg in 0..4 {
        let mut valves = vec![0.0; 8];
        valves[2 * seg + 1] = 1.0; // the right chamber: kappa > 0
        let mut moments = vec![0.0; 5];
        moments[seg] = moment;
        moments[seg + 1] = -moment;
        let kappa = settled_curvatures(&m, &valves, p, &moments);
        let ei = a.bending_stiffness * scale[seg];
        let a_dp = ei * gain[seg] * a.kappa_max * (p / a.p_sat).tanh();
        for (j, &k) in kappa.iter().enumerate() {
            let expected = if j == seg {
                offset[j] + (a_dp + moment) / ei
            } else {
                offset[j]
            };
            println!("segment {seg} loaded: kappa_{j} = {k:.12} (analytic {expected:.12})");
            assert!(
                (k - expected).abs() < 1e-9 * (1.0 + expected.abs()),
                "{seg} {j}: {k} vs {expected}"
            );
        }
    }
}

#[test]
fn without_friction_the_pressure_work_is_the_energy_gained_plus_the_damping_loss() {
    // d(T + V)/dt = sum_j l2 a_j kappa_dot_j - sum_j l2 c_j kappa_dot_j^2: the
    // powers sampled at every step, integrated by the trapezoidal rule
    let m = compliant(|m| {
        m.mu_t = 0.0;
        m.mu_n = 0.0;
        m.segments.offset = vec![1.0, -0.5, 0.0, 0.5];
        m.segments.stiffness_scale = vec![1.0, 0.8, 1.2, 1.0];
    });
    let l2 = m.spec().l2;
    let balance = |h: f64| {
        let mut sim = Simulator::new(
            m.clone(),
            Drive::SquareWave(SquareWaveValves::new(1.0, 3.75)),
            Solver::Rk4,
        )
        .unwrap();
        let ext = [2e-3, 0.0, 0.0, 0.0, -1e-3];
        sim.set_link_moments(&ext).unwrap();
        let mut moment = vec![0.0; 4];
        let mut sample = |sim: &mut Simulator| {
            let act = sim.actuator_state().to_vec();
            compliant_moments(&m, &act, &mut moment);
            let o = sim.observe();
            let (kappa, kd) = (o.kappa.to_vec(), o.kappa_dot.to_vec());
            let energy = o.kinetic_energy() + elastic_energy(&m, &kappa);
            let c = m.segment_damping();
            let p_ext: f64 = (0..5).map(|i| ext[i] * o.shape.theta_dot[i]).sum();
            let p_act: f64 = (0..4).map(|j| l2 * moment[j] * kd[j]).sum::<f64>() + p_ext;
            let p_damp: f64 = (0..4).map(|j| l2 * c[j] * kd[j] * kd[j]).sum();
            (energy, p_act, p_damp)
        };
        let (e0, mut pa, mut pd) = sample(&mut sim);
        let (mut work, mut loss) = (0.0, 0.0);
        let steps = (2.0 / h).round() as usize;
        for k in 1..=steps {
            sim.advance(k as f64 * h, h).unwrap();
            let (_, pa1, pd1) = sample(&mut sim);
            work += 0.5 * h * (pa + pa1);
            loss += 0.5 * h * (pd + pd1);
            (pa, pd) = (pa1, pd1);
        }
        let (e1, _, _) = sample(&mut sim);
        let residual = (e1 - e0) + loss - work;
        println!("h = {h:e}: work {work:.6e} J, energy gained {:.6e} J, damping loss {loss:.6e} J, residual {residual:.3e} J", e1 - e0);
        assert!(work > 1e-4 && loss > 1e-4, "{work} {loss}");
        residual / work
    };
    let (r1, r2) = (balance(2e-4), balance(1e-4));
    println!(
        "relative residuals {r1:.3e}, {r2:.3e}: order {:.2}",
        (r1 / r2).abs().log2()
    );
    // the quadrature's second order, the energy exact to it
    assert!(r2.abs() < 2e-8, "{r2}");
    assert!(((r1 / r2).abs().log2() - 2.0).abs() < 0.3, "{r1} {r2}");
}

#[test]
fn without_friction_momentum_is_conserved_for_every_explicit_solver() {
    let m = compliant(|m| {
        m.mu_t = 0.0;
        m.mu_n = 0.0;
        m.segments.offset = vec![2.0, -1.0, 0.0, 1.0];
    });
    let drive = Drive::SquareWave(SquareWaveValves::new(1.0, 3.75));
    for (solver, dt, tol) in [
        (Solver::Euler, 1e-4, 1e-3),
        // the shape's fastest inertial mode (segments bent in a zigzag) decays
        // within about 0.3 ms: rk4 is stable below 5e-4 s
        (Solver::Rk4, 1e-4, 1e-9),
        (
            Solver::Dopri5 {
                rtol: 1e-10,
                atol: 1e-13,
            },
            1e-2,
            1e-9,
        ),
    ] {
        let tr = run(&m, drive.clone(), 3.0, dt, solver, 0.05);
        let max_com = tr.com.iter().map(|c| c[0].abs().max(c[1].abs())).fold(0.0, f64::max);
        // the angular momentum of the snake turning at 1 rad/s as a rigid body
        let l_scale = m.spec().mass * m.spec().body_length().powi(2);
        let max_l = tr.angular_momentum.iter().map(|l| l.abs()).fold(0.0, f64::max);
        println!("{}: max |com| {max_com:e} m, max |L| {max_l:e} kg m^2/s", solver.name());
        assert!(max_com < 1e-14, "{}: the CoM moved {max_com}", solver.name());
        assert!(max_l < tol * l_scale, "{}: L = {max_l}", solver.name());
        // the shape still changes and turns the body (a geometric phase)
        let swing = tr.heading.iter().fold(0.0f64, |a, h| a.max(h.abs()));
        assert!(swing > 0.01, "{}: {swing}", solver.name());
    }
    // the stability limit of rk4 that the zigzag mode sets (docs/model.md section
    // 8.4): at 1e-3 s the angular momentum runs away within 3 s, at 5e-4 s not
    let unstable = |dt: f64| {
        let l_scale = m.spec().mass * m.spec().body_length().powi(2);
        match softsnake::rollout(
            &m,
            drive.clone(),
            &softsnake::RolloutOptions {
                duration: 3.0,
                dt,
                solver: Solver::Rk4,
                record_dt: 0.05,
            },
        ) {
            Err(SnakeError::NonFinite { .. }) => true,
            Ok(tr) => tr.angular_momentum.iter().any(|l| l.abs() > 1e-3 * l_scale),
            Err(e) => panic!("{e}"),
        }
    };
    let (coarse, fine) = (unstable(1e-3), unstable(5e-4));
    assert!(coarse && !fine, "{coarse} {fine}");
}

#[test]
fn results_are_continuous_as_a_curvature_crosses_zero() {
    let at = |b: f64| {
        let m = compliant(|m| m.segments.offset = vec![b, 0.0, 0.0, 0.0]);
        run(&m, gait(), 2.0, 1e-2, TIGHT, 0.5)
    };
    let (a, b, c) = (at(0.0), at(1e-9), at(-1e-9));
    for (x, y) in [(&a, &b), (&a, &c)] {
        let (dk, dp) = distance(x, y);
        assert!(dk < 1e-7 && dp < 1e-9, "{dk} {dp}");
        for (h0, h1) in x.heading.iter().zip(&y.heading) {
            assert!((h0 - h1).abs() < 1e-8);
        }
    }
}

#[test]
fn explicit_solvers_agree_on_the_compliant_model() {
    let m = compliant(|m| m.segments.offset = vec![0.5, 0.0, -0.5, 0.0]);
    let reference = run(&m, gait(), 2.0, 1e-2, TIGHT, 1.0);
    for (solver, dt, bound) in [(Solver::Rk4, 5e-5, 1e-9), (Solver::Euler, 2e-5, 1e-4)] {
        let tr = run(&m, gait(), 2.0, dt, solver, 1.0);
        let (dk, dp) = distance(&tr, &reference);
        println!("{}: {dk:.3e} 1/m, {dp:.3e} m", solver.name());
        assert!(dp < bound * m.spec().body_length(), "{}: {dp}", solver.name());
    }
}

fn unsupported(r: Result<Simulator, SnakeError>) -> String {
    match r {
        Err(SnakeError::Unsupported(msg)) => msg,
        other => panic!("expected Unsupported, got {other:?}"),
    }
}

#[test]
fn inputs_a_compliant_model_cannot_take_are_refused_by_name() {
    let valves = || Drive::HeldValves { pressure: 3.0 };
    // exact Coulomb with an explicit solver
    let coulomb = compliant(|m| m.friction = FrictionLaw::Coulomb);
    for solver in [Solver::Euler, Solver::Rk4] {
        let msg = unsupported(Simulator::new(coulomb.clone(), valves(), solver));
        assert!(msg.contains("coulomb") && msg.contains(solver.name()), "{msg}");
    }
    // exact Coulomb with the implicit solver (not implemented), and prescribed curvatures
    let msg = unsupported(Simulator::new(coulomb.clone(), valves(), Solver::Implicit));
    assert!(msg.contains("coulomb") && msg.contains("compliant"), "{msg}");
    let m = compliant(|_| ());
    assert!(Simulator::new(m.clone(), valves(), Solver::Implicit).is_ok());
    let msg = unsupported(Simulator::new(
        m.clone(),
        Drive::Curvature(softsnake::Serpentine::paper()),
        Solver::Rk4,
    ));
    assert!(msg.contains("compliant") && msg.contains("valves"), "{msg}");
    // a compliant simulator takes only compliant models, and the reverse
    let mut sim = Simulator::new(m.clone(), valves(), Solver::Rk4).unwrap();
    let kinematic = Model::new(SnakeModel::paper_robot()).unwrap();
    match sim.reset_with_model(kinematic.clone()) {
        Err(SnakeError::InvalidParameter { field, .. }) => assert_eq!(field, "actuator"),
        other => panic!("{other:?}"),
    }
    // link moments: one per link, finite; a kinematic model has none
    match sim.set_link_moments(&[0.0; 4]) {
        Err(SnakeError::InvalidParameter { field, .. }) => assert_eq!(field, "link_moments"),
        other => panic!("{other:?}"),
    }
    match sim.set_link_moments(&[0.0, 0.0, f64::NAN, 0.0, 0.0]) {
        Err(SnakeError::InvalidParameter { field, .. }) => assert_eq!(field, "link_moments[2]"),
        other => panic!("{other:?}"),
    }
    let mut rigid = Simulator::new(kinematic, valves(), Solver::Rk4).unwrap();
    assert!(matches!(
        rigid.set_link_moments(&[0.0; 5]),
        Err(SnakeError::Unsupported(_))
    ));
    // the actuators alone cannot be advanced: they feel the body
    assert!(matches!(
        sim.advance_actuators(1.0, 1e-2),
        Err(SnakeError::Unsupported(_))
    ));
}

#[test]
fn the_state_holds_the_curvature_rates_after_the_actuators() {
    let m = compliant(|m| m.segments.offset = vec![0.5, 0.0, 0.0, -0.5]);
    let mut sim = Simulator::new(m, Drive::HeldValves { pressure: 3.75 }, Solver::Rk4).unwrap();
    assert_eq!(sim.actuator_state().len(), 4 * 3 + 4);
    sim.set_valves(&[0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]).unwrap();
    sim.advance(0.2, 1e-4).unwrap();
    let act = sim.actuator_state().to_vec();
    let o = sim.observe_state();
    for j in 0..4 {
        assert_eq!(o.kappa[j], act[3 * j + 2]);
        assert_eq!(o.kappa_dot[j], act[12 + j]);
    }
    assert!(
        o.kappa[0] > 1.0 && o.kappa[2] < -1.0 && o.kappa_dot[0] > 0.0,
        "{:?}",
        o.kappa
    );
}

/// Half the peak-to-peak swing of each segment's curvature after `t0`, 1/m.
fn amplitudes(tr: &Trajectory, t0: f64) -> Vec<f64> {
    let n_seg = tr.n_links - 1;
    let i0 = tr.t.iter().position(|&t| t >= t0).unwrap();
    (0..n_seg)
        .map(|j| {
            let k = tr.kappa[i0 * n_seg..].iter().skip(j).step_by(n_seg);
            let (lo, hi) = k.fold((f64::MAX, f64::MIN), |(lo, hi), &x| (lo.min(x), hi.max(x)));
            0.5 * (hi - lo)
        })
        .collect()
}

#[test]
fn the_unloaded_step_response_is_the_kinematic_one_up_to_the_link_inertia() {
    // a free snake (no friction): one chamber opened at 3.75 psi. The links'
    // inertia is all that loads the segment; as it vanishes (m, J -> 0 with their
    // ratio kept) the step response becomes Eq. 22's two exponentials exactly,
    // at first order
    let valves = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0];
    let step = |m: &Model| {
        let mut sim = Simulator::new(m.clone(), Drive::HeldValves { pressure: 3.75 }, TIGHT).unwrap();
        sim.set_valves(&valves).unwrap();
        (1..=150)
            .map(|k| {
                sim.advance(k as f64 * 0.01, 1e-2).unwrap();
                sim.observe_state().kappa.to_vec()
            })
            .collect::<Vec<_>>()
    };
    let free = |s: &mut SnakeModel| {
        s.mu_t = 0.0;
        s.mu_n = 0.0;
    };
    let kinematic = step(
        &Model::new({
            let mut s = SnakeModel::paper_robot();
            free(&mut s);
            s
        })
        .unwrap(),
    );
    let mut devs = Vec::new();
    for scale in [1.0, 0.25, 0.0625] {
        let m = compliant(|s| {
            free(s);
            s.mass *= scale;
            s.inertia *= scale;
        });
        let dev = step(&m)
            .iter()
            .zip(&kinematic)
            .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()))
            .fold(0.0, f64::max);
        println!("link inertia x {scale}: max |kappa - kappa_kin| = {dev:.4e} 1/m");
        devs.push(dev);
    }
    // docs/model.md section 8.3: 0.18 1/m at the prototype's inertia, 0.9 % of
    // the 21 1/m step
    assert!((devs[0] - 0.18).abs() < 0.005, "{devs:?}");
    for w in devs.windows(2) {
        let order = (w[0] / w[1]).log(4.0);
        assert!((order - 1.0).abs() < 0.1, "{devs:?}: order {order}");
    }
}

#[test]
fn the_papers_floor_shrinks_the_curvature_amplitude_of_the_papers_gait() {
    // the square-wave valve gait at the paper's 1/3 Hz and 3.75 psi on the
    // paper's floor: the loaded segments swing less than the free ones
    let gait = || Drive::SquareWave(SquareWaveValves::new(1.0 / 3.0, 3.75));
    let kinematic = run(
        &Model::new(SnakeModel::paper_robot()).unwrap(),
        gait(),
        12.0,
        5e-5,
        Solver::Rk4,
        0.01,
    );
    let loaded = run(&compliant(|_| ()), gait(), 12.0, 5e-5, Solver::Rk4, 0.01);
    let (a_kin, a_soft) = (amplitudes(&kinematic, 6.0), amplitudes(&loaded, 6.0));
    let ratio: Vec<f64> = a_soft.iter().zip(&a_kin).map(|(s, k)| s / k).collect();
    println!("amplitudes, kinematic {a_kin:.2?} 1/m, compliant {a_soft:.2?} 1/m, ratio {ratio:.3?}");
    // docs/model.md section 8.4: the kinematic amplitude 20.58 1/m; the loaded
    // amplitudes 0.91, 0.91, 0.91 and 1.04 of it from head to tail
    for a in &a_kin {
        assert!((a - 20.58).abs() < 0.005, "{a_kin:?}");
    }
    for (r, stated) in ratio.iter().zip([0.91, 0.91, 0.91, 1.04]) {
        assert!((r - stated).abs() < 0.005, "{ratio:?}");
    }
}

#[test]
fn an_environment_steps_a_compliant_model_at_50_ms() {
    // a scene whose model is compliant (the implicit solver at the default 50 ms
    // physics step): every environment steps finitely, without a failure
    let mut model = SnakeModel::paper_robot();
    model.actuator.kind = ActuatorKind::Compliant;
    let toml = format!("[model]\n{}", model.to_toml().replace("\n[", "\n[model."));
    let scene = softsnake::env::scene::Scene::from_toml(&toml).unwrap();
    let mut b = softsnake::env::batch::Batch::new(scene, 2, 0, Some(1)).unwrap();
    let mut buf = softsnake::env::batch::StepBuffers::new(&b);
    let mut obs = vec![0.0f32; 2 * b.obs_dim()];
    b.reset(Some(1), &mut obs).unwrap();
    for s in 0..200 {
        let a: Vec<u8> = (0..2 * b.action_dim()).map(|k| ((k + s / 10) % 3 == 0) as u8).collect();
        b.step(softsnake::env::actions::Actions::Valves(&a), buf.outputs())
            .unwrap();
        assert!(buf.obs.iter().all(|x| x.is_finite()), "step {s}");
    }
    assert_eq!(b.failures(), 0);
}

/// Half the peak-to-peak swing of each segment's observed curvature (the first
/// observation group) after 6 s of the paper's gait (the square-wave valve gait
/// at 1/3 Hz, 3.75 psi) played as valve actions in an environment of the
/// prototype on the paper's floor, 1/m.
fn env_amplitudes(actuator: &str) -> Vec<f32> {
    use softsnake::env::{actions::Actions, batch::Batch, batch::StepBuffers, scene::Scene};
    let scene = Scene::from_toml(&format!(
        "preset = \"paper_robot\"\nactuator = \"{actuator}\"\nepisode_seconds = 60.0\n[randomize]\nenabled = false"
    ))
    .unwrap();
    let mut b = Batch::new(scene, 1, 0, Some(1)).unwrap();
    let (d, n_seg) = (b.obs_dim(), b.action_dim() / 2);
    let mut buf = StepBuffers::new(&b);
    let mut obs = vec![0.0f32; d];
    b.reset(Some(0), &mut obs).unwrap();
    let gait = SquareWaveValves::new(1.0 / 3.0, 3.75);
    let (mut lo, mut hi) = (vec![f32::MAX; n_seg], vec![f32::MIN; n_seg]);
    let mut valves = vec![0.0; 2 * n_seg];
    for step in 0..240 {
        gait.valves_at(n_seg + 1, (step as f64 + 0.5) * 0.05, &mut valves);
        let a: Vec<u8> = valves.iter().map(|&v| v as u8).collect();
        b.step(Actions::Valves(&a), buf.outputs()).unwrap();
        assert!(buf.obs.iter().all(|x| x.is_finite()));
        if step >= 120 {
            for j in 0..n_seg {
                lo[j] = lo[j].min(buf.obs[j]);
                hi[j] = hi[j].max(buf.obs[j]);
            }
        }
    }
    assert_eq!(b.failures(), 0);
    lo.iter().zip(&hi).map(|(l, h)| 0.5 * (h - l)).collect()
}

#[test]
fn in_an_environment_the_papers_floor_shrinks_the_curvature_amplitude() {
    // the bend sensor's reading (the curvature state) of a compliant snake swings
    // less than the kinematic one's under the paper's gait, in the environment's
    // 50 ms steps as in the fine rk4 rollout above
    let (kin, soft) = (env_amplitudes("kinematic"), env_amplitudes("compliant"));
    let ratio: Vec<f32> = soft.iter().zip(&kin).map(|(s, k)| s / k).collect();
    println!("environment amplitudes: kinematic {kin:.2?} 1/m, compliant {soft:.2?} 1/m, ratio {ratio:.3?}");
    // docs/model.md section 8.4: 20.57 1/m kinematic; 0.91, 0.91, 0.91 and 1.04
    // of it compliant (the fine rollout's 0.914, 0.912, 0.909, 1.040)
    for a in &kin {
        assert!((a - 20.57).abs() < 0.01, "{kin:?}");
    }
    for (r, stated) in ratio.iter().zip([0.914, 0.913, 0.905, 1.040]) {
        assert!((r - stated).abs() < 0.005, "{ratio:?}");
    }
}

/// Observed orders of convergence between consecutive halvings.
fn orders(errors: &[(f64, f64)]) -> Vec<(f64, f64)> {
    errors
        .windows(2)
        .map(|w| ((w[0].0 / w[1].0).log2(), (w[0].1 / w[1].1).log2()))
        .collect()
}

#[test]
fn the_implicit_step_converges_at_second_order_to_dopri5() {
    // the prototype on the paper's floor under a valve gait: the implicit step
    // against a tight dopri5 reference as the step halves (docs/model.md
    // section 8.4 states the errors and orders)
    let m = compliant(|_| ());
    let reference = run(&m, gait(), 2.0, 1e-2, TIGHT, 0.1);
    let errors: Vec<(f64, f64)> = [0.0125, 0.00625, 0.003125]
        .iter()
        .map(|&h| {
            let (dk, dp) = distance(&run(&m, gait(), 2.0, h, Solver::Implicit, 0.1), &reference);
            println!("h = {h}: max |kappa - kappa_ref| = {dk:.4e} 1/m, max |p - p_ref| = {dp:.4e} m");
            (dk, dp)
        })
        .collect();
    let orders = orders(&errors);
    println!("observed orders (curvature, CoM): {orders:.3?}");
    for ((order_k, order_p), (stated_k, stated_p)) in orders.iter().zip([(2.12, 1.77), (2.27, 1.98)]) {
        assert!((order_k - stated_k).abs() < 0.02, "curvature order {order_k}");
        assert!((order_p - stated_p).abs() < 0.02, "CoM order {order_p}");
    }
}

#[test]
fn the_implicit_step_is_stable_and_close_at_the_environments_50_ms() {
    // one 50 ms step per control period, as the environments take: the shape's
    // stiff modes (the damping EI tau2 against the links' inertia, decaying
    // within a millisecond) are damped, not resolved; over 2 s the curvatures
    // stay within 0.81 1/m of dopri5's (4 % of the 21 1/m amplitude) and the CoM
    // within 0.52 mm (docs/model.md section 8.4)
    let m = compliant(|_| ());
    let reference = run(&m, gait(), 2.0, 1e-2, TIGHT, 0.1);
    let (dk, dp) = distance(&run(&m, gait(), 2.0, 0.05, Solver::Implicit, 0.1), &reference);
    println!("h = 50 ms: {dk:.4e} 1/m, {dp:.4e} m");
    assert!((dk - 0.806).abs() < 0.005, "{dk}");
    assert!((dp - 5.20e-4).abs() < 0.05e-4, "{dp}");
    // and a long run stays bounded: a minute of the gait
    let tr = run(&m, gait(), 60.0, 0.05, Solver::Implicit, 0.05);
    let a = amplitudes(&tr, 30.0);
    println!("amplitudes after 30 s: {a:.3?} 1/m");
    assert!(a.iter().all(|a| (15.0..25.0).contains(a)), "{a:?}");
}

#[test]
fn the_implicit_stiff_limit_is_the_kinematic_model() {
    // as the first test, with the implicit step at 2 ms: the curvatures and the
    // CoM path converge to the kinematic model's at first order in 1 / s
    let kinematic = Model::new(SnakeModel::paper_robot()).unwrap();
    let reference = run(&kinematic, gait(), 3.0, 1e-2, TIGHT, 0.05);
    let errors: Vec<(f64, f64)> = [16.0, 64.0, 256.0]
        .iter()
        .map(|&s| {
            let m = compliant(|m| m.actuator.bending_stiffness *= s);
            let (dk, dp) = distance(&run(&m, gait(), 3.0, 2e-3, Solver::Implicit, 0.05), &reference);
            println!("EI x {s}: {dk:.4e} 1/m, {dp:.4e} m");
            (dk, dp)
        })
        .collect();
    // the scales go up by 4: half the log2 of the error ratio is the order in 1 / s
    let orders: Vec<(f64, f64)> = orders(&errors).iter().map(|(k, p)| (k / 2.0, p / 2.0)).collect();
    println!("observed orders in 1 / s (curvature, CoM): {orders:.3?}");
    // docs/model.md section 8.5: curvature 1.00 and 1.01, CoM 0.87 and 0.95, as
    // with dopri5 (the implicit step's own error at 2 ms is far below these)
    for (&(order_k, order_p), (stated_k, stated_p)) in orders.iter().zip([(1.00, 0.87), (1.01, 0.95)]) {
        assert!((order_k - stated_k).abs() < 0.01, "curvature order {order_k}");
        assert!((order_p - stated_p).abs() < 0.01, "CoM order {order_p}");
    }
}

#[test]
fn without_friction_the_implicit_step_conserves_momentum() {
    // BDF2 on the linear and angular momenta: without friction the CoM stays put
    // and the angular momentum about it stays 0 to round-off, at 50 ms as at 1 ms
    let m = compliant(|m| {
        m.mu_t = 0.0;
        m.mu_n = 0.0;
        m.segments.offset = vec![2.0, -1.0, 0.0, 1.0];
    });
    let drive = Drive::SquareWave(SquareWaveValves::new(1.0, 3.75));
    let l_scale = m.spec().mass * m.spec().body_length().powi(2);
    for dt in [0.05, 1e-3] {
        let tr = run(&m, drive.clone(), 3.0, dt, Solver::Implicit, 0.05);
        let max_com = tr.com.iter().map(|c| c[0].abs().max(c[1].abs())).fold(0.0, f64::max);
        let max_l = tr.angular_momentum.iter().map(|l| l.abs()).fold(0.0, f64::max);
        println!("dt = {dt}: max |com| {max_com:e} m, max |L| {max_l:e} kg m^2/s");
        assert!(max_com < 1e-14, "{dt}: the CoM moved {max_com}");
        assert!(max_l < 1e-12 * l_scale, "{dt}: L = {max_l}");
        let swing = tr.heading.iter().fold(0.0f64, |a, h| a.max(h.abs()));
        assert!(swing > 0.01, "{dt}: {swing}");
    }
}

#[test]
fn scene_keys_set_the_actuator_and_randomise_the_stiffness_of_compliant_snakes_only() {
    use softsnake::env::{batch::Batch, scene::Scene};
    // the scene keys and the preset make the same model
    let keyed = Scene::from_toml("preset = \"paper_robot\"\nactuator = \"compliant\"").unwrap();
    let preset = Scene::from_toml("preset = \"paper_robot_compliant\"").unwrap();
    assert_eq!(keyed.base_model().unwrap(), preset.base_model().unwrap());
    let soft = Scene::from_toml("preset = \"paper_robot_compliant\"\nbending_stiffness = 2e-3").unwrap();
    assert_eq!(soft.base_model().unwrap().actuator.bending_stiffness, 2e-3);
    // each episode's compliant snake draws its segments' stiffness in 1 +- 0.2;
    // a kinematic snake draws none (its random stream is the one of before)
    let b = Batch::new(preset, 8, 3, Some(1)).unwrap();
    let scales: Vec<f64> = (0..8)
        .flat_map(|i| b.env_model(i).unwrap().segments.stiffness_scale.clone())
        .collect();
    assert_eq!(scales.len(), 32);
    assert!(scales.iter().all(|s| (0.8..=1.2).contains(s)), "{scales:?}");
    assert!(scales.iter().any(|s| (s - 1.0).abs() > 0.1), "{scales:?}");
    let rigid = Batch::new(Scene::from_toml("preset = \"paper_robot\"").unwrap(), 2, 3, Some(1)).unwrap();
    assert!(rigid.env_model(0).unwrap().segments.stiffness_scale.is_empty());
    // bad values name their key
    for (text, field) in [
        ("bending_stiffness = 0.0", "bending_stiffness"),
        ("bending_stiffness = -1e-3", "bending_stiffness"),
        ("bending_stiffness = nan", "bending_stiffness"),
        ("bending_stiffness = inf", "bending_stiffness"),
        ("[randomize]\nstiffness = -0.1", "randomize.stiffness"),
        ("[randomize]\nstiffness = 1.5", "randomize.stiffness"),
    ] {
        match Scene::from_toml(&format!("preset = \"paper_robot_compliant\"\n{text}")) {
            Err(SnakeError::InvalidParameter { field: f, .. }) => assert_eq!(f, field, "{text}"),
            other => panic!("{text}: {other:?}"),
        }
    }
    match Scene::from_toml("actuator = \"soft\"") {
        Err(SnakeError::Parse { message, .. }) => assert!(message.contains("compliant"), "{message}"),
        other => panic!("{other:?}"),
    }
}
