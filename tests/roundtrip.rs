//! Lossless round trips: a model or a scene written as TOML or JSON and read
//! back is the same, bit for bit, for any finite values (the Python pickle and
//! the Ray workers ship models as JSON).

use proptest::prelude::*;
use proptest::test_runner::FileFailurePersistence;
use softsnake::env::scene::Scene;
use softsnake::{FrictionLaw, SnakeModel};

/// Any finite float of a realistic sign and exponent range, with every mantissa bit used.
fn real(lo_exp: i32, hi_exp: i32) -> impl Strategy<Value = f64> {
    (any::<u64>(), lo_exp..hi_exp).prop_map(|(bits, e)| {
        let mantissa = 1.0 + (bits >> 12) as f64 / (1u64 << 52) as f64;
        mantissa * 2f64.powi(e)
    })
}

fn model() -> impl Strategy<Value = SnakeModel> {
    (
        (2usize..9, real(-12, -6), real(-8, -4), real(-7, -3), real(-12, -8)),
        (real(-5, -2), real(-2, 0), real(-5, -2)),
        (real(-5, -2), real(-4, -1), real(3, 5), real(0, 2)),
        proptest::collection::vec(real(-1, 0), 8),
        any::<bool>(),
    )
        .prop_map(
            |((n, l1, l2, mass, inertia), (mu_t, mu_n, eps), (tau1, tau2, kmax, psat), seg, coulomb)| {
                let mut m = SnakeModel::paper_simulation();
                m.n_links = n;
                m.l1 = l1;
                m.l2 = l2;
                m.mass = mass;
                m.inertia = inertia;
                m.mu_t = mu_t;
                m.mu_n = mu_n;
                m.friction_eps = eps;
                m.actuator.tau1 = tau1;
                m.actuator.tau2 = tau2;
                m.actuator.kappa_max = kmax;
                m.actuator.p_sat = psat;
                m.segments.gain = seg[..n - 1].iter().map(|g| 0.5 + g).collect();
                m.segments.offset = seg[..n - 1].iter().map(|g| g - 0.7).collect();
                m.link_friction_scale = (0..n).map(|i| 0.8 + seg[i % 8] * 0.3).collect();
                m.friction = if coulomb {
                    FrictionLaw::Coulomb
                } else {
                    FrictionLaw::Tanh
                };
                m
            },
        )
}

proptest! {
    // a failing case's seed is saved beside this file (roundtrip.proptest-regressions)
    #![proptest_config(ProptestConfig {
        cases: 300,
        failure_persistence: Some(Box::new(FileFailurePersistence::WithSource("proptest-regressions"))),
        ..ProptestConfig::default()
    })]

    #[test]
    fn models_round_trip_through_json_and_toml_bit_for_bit(m in model()) {
        m.validate().unwrap();
        let json = SnakeModel::from_json(&m.to_json()).unwrap();
        prop_assert_eq!(&json, &m);
        let toml = SnakeModel::from_toml(&m.to_toml()).unwrap();
        prop_assert_eq!(&toml, &m);
    }

    #[test]
    fn scenes_round_trip_through_toml_bit_for_bit(m in model(), period in real(-6, -3), weight in real(-3, 1)) {
        let mut s = Scene {
            model: Some(m),
            preset: None,
            ..Scene::default()
        };
        s.control_period = period;
        s.physics_dt = period;
        s.task.progress_weight = weight;
        s.task.goal_distance = [weight, 2.0 * weight];
        let back = Scene::from_toml(&s.to_toml()).unwrap();
        prop_assert_eq!(back, s);
    }
}

#[test]
fn a_float_that_json_parsing_used_to_round_off_comes_back_exactly() {
    // 0.9378037419593965 came back one ulp lower before
    let mut m = SnakeModel::paper_simulation();
    m.mu_n = 0.937_803_741_959_396_5;
    assert_eq!(
        SnakeModel::from_json(&m.to_json()).unwrap().mu_n.to_bits(),
        m.mu_n.to_bits()
    );
}

#[test]
fn a_preset_beside_a_model_table_is_refused_by_name() {
    let s = Scene {
        preset: Some("paper_robot".into()),
        model: Some(SnakeModel::paper_simulation()),
        ..Scene::default()
    };
    let e = Scene::from_toml(&s.to_toml()).unwrap_err().to_string();
    assert!(e.contains("`preset`") && e.contains("[model]"), "{e}");
}
