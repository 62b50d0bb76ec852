//! Numerical stress: random models and gaits over the valid parameter space,
//! at a size that fits CI (`PROPTEST_CASES` raises it for a soak).
//!
//! Asserted for every case: no panic, no NaN/Inf (a failure is an error, never
//! a silent NaN), and friction only dissipates: the kinetic energy never exceeds
//! what the shape motion alone can carry (the kinetic energy of the prescribed
//! shape velocities, bounded from the gait) by more than round-off.

use proptest::prelude::*;
use softsnake::{rollout, Drive, FrictionLaw, Model, RolloutOptions, Serpentine, SnakeModel, Solver, SquareWaveValves};

fn model_strategy() -> impl Strategy<Value = SnakeModel> {
    (
        2usize..=64,
        prop_oneof![Just(0.0), 1e-3..0.02f64],
        0.005..0.08f64,
        1e-3..1.0f64,
        prop_oneof![1e-9..1e-6f64, 1e-6..1e-3f64],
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

fn config() -> ProptestConfig {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(24);
    ProptestConfig {
        cases,
        ..ProptestConfig::default()
    }
}

proptest! {
    #![proptest_config(config())]

    /// The implicit solver stays finite and dissipative at any step up to 50 ms,
    /// for curvatures up to the physical limit of a segment.
    #[test]
    fn implicit_solver_is_finite_and_dissipative(
        spec in model_strategy(),
        amp_frac in 0.0..1.0f64,
        omega in 0.1..12.0f64,
        bias_frac in -0.3..0.3f64,
        dt in prop_oneof![1e-4..1e-3f64, 1e-3..5e-2f64],
    ) {
        let model = Model::new(spec.clone()).unwrap();
        let lim = spec.kappa_limit();
        let mut gait = Serpentine::new(amp_frac * 0.7 * lim, omega);
        gait.bias = vec![bias_frac * 0.3 * lim; spec.n_links - 1];
        let duration = (200.0 * dt).clamp(0.05, 2.0);
        let opts = RolloutOptions { duration, dt, solver: Solver::Implicit, record_dt: duration / 10.0 };
        let traj = rollout(&model, Drive::Curvature(gait), &opts);
        let traj = match traj {
            Ok(t) => t,
            Err(e) => return Err(TestCaseError::fail(format!("{e}"))),
        };
        prop_assert!(traj.com.iter().all(|c| c[0].is_finite() && c[1].is_finite()));
        prop_assert!(traj.heading.iter().all(|h| h.is_finite()));
        if traj.contact_uncertified > 0 {
            eprintln!("uncertified Coulomb steps: {} of {}", traj.contact_uncertified, traj.steps);
        }
        prop_assert!(traj.contact_uncertified * 100 <= traj.steps, "{} of {} Coulomb steps uncertified", traj.contact_uncertified, traj.steps);
        // Bounded energy: friction only removes energy, so the body's motion is
        // driven by the shape motion alone. Its scale: link angular rates up to
        // sum_j l2 |kappa_dot_j| <= (N-1) l2 A omega, link speeds up to a body
        // length times that; a blow-up exceeds this bound (with a margin of 10
        // for the rotation the shape changes induce) by orders of magnitude.
        let n = spec.n_links as f64;
        let rate = 2.0 * (n - 1.0) * spec.l2 * amp_frac * 0.7 * lim * omega;
        let v_max = spec.body_length() * rate;
        let ke_bound = 10.0 * 0.5 * n * (spec.mass * v_max * v_max + spec.inertia * rate * rate);
        let ke_max = traj.kinetic_energy.iter().fold(0.0f64, |a, &b| a.max(b));
        prop_assert!(ke_max <= 1.0001 * ke_bound + 1e-300, "KE {} above the bound {}", ke_max, ke_bound);
    }

    /// The valve-driven snake (actuator dynamics) is finite for any pressure
    /// and frequency, with both friction laws.
    #[test]
    fn valve_gait_is_finite(
        spec in model_strategy(),
        f in 0.05..5.0f64,
        p in 0.0..10.0f64,
        dt in 1e-3..5e-2f64,
    ) {
        let model = Model::new(spec).unwrap();
        let opts = RolloutOptions { duration: 2.0, dt, solver: Solver::Implicit, record_dt: 0.5 };
        let traj = rollout(&model, Drive::SquareWave(SquareWaveValves::new(f, p)), &opts)
            .map_err(|e| TestCaseError::fail(format!("{e}")))?;
        prop_assert!(traj.com.iter().all(|c| c[0].is_finite() && c[1].is_finite()));
        prop_assert!(traj.kappa.iter().all(|k| k.abs() <= model.spec().actuator.kappa_max * 1.0001));
    }
}
