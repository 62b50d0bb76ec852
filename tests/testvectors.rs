//! The independent rollouts of `shared/testvectors/short_rollouts.json` pin down
//! the conventions (head, signs, initial state, heading). Every record must be
//! reproduced to the README's figures (Tests section: "reproduced to 4e-13 (dopri5)
//! and 3e-12 (rk4)") by the converged explicit solvers.

use std::path::PathBuf;

use serde_json::Value;
use softsnake::{rollout, Drive, FrictionLaw, Model, RolloutOptions, Serpentine, SnakeModel, Solver};

/// The shared copy when it is there (it is authoritative), else the copy
/// committed beside this test.
fn vectors_path() -> PathBuf {
    if let Ok(p) = std::env::var("SOFTSNAKE_TESTVECTORS") {
        return PathBuf::from(p);
    }
    let manifest = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    for dir in manifest.ancestors() {
        let p = dir.join("shared/testvectors/short_rollouts.json");
        if p.is_file() {
            return p;
        }
    }
    manifest.join("tests/data/short_rollouts.json")
}

fn f(v: &Value) -> f64 {
    v.as_f64().expect("number")
}

fn case_model(c: &Value) -> Model {
    let m = &c["model"];
    let spec = SnakeModel {
        n_links: m["n_links"].as_u64().unwrap() as usize,
        l1: f(&m["l1"]),
        l2: f(&m["l2"]),
        mass: f(&m["mass"]),
        inertia: f(&m["inertia"]),
        gravity: f(&m["gravity"]),
        mu_t: f(&m["mu_t"]),
        mu_n: f(&m["mu_n"]),
        friction: FrictionLaw::parse(m["friction"].as_str().unwrap()).unwrap(),
        friction_eps: f(&m["friction_eps"]),
        ..SnakeModel::paper_simulation()
    };
    Model::new(spec).unwrap()
}

fn case_gait(c: &Value) -> Serpentine {
    let g = &c["gait"];
    assert_eq!(g["kind"], "serpentine");
    let mut s = Serpentine::new(f(&g["amplitude"]), f(&g["omega"]));
    s.delta = Some(f(&g["delta"]));
    s.bias = g["bias"].as_array().unwrap().iter().map(f).collect();
    s
}

fn check(solver: Solver, dt: f64, tol: f64) {
    let path = vectors_path();
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let doc: Value = serde_json::from_str(&text).unwrap();
    let cases = doc["cases"].as_array().unwrap();
    assert!(cases.len() >= 2, "expected the two test-vector cases");
    for c in cases {
        let model = case_model(c);
        let n = model.n_links();
        let recs = c["records"].as_array().unwrap();
        let record_dt = f(&recs[1]["t"]) - f(&recs[0]["t"]);
        let duration = f(&recs[recs.len() - 1]["t"]);
        let opts = RolloutOptions {
            duration,
            dt,
            solver,
            record_dt,
        };
        let traj = rollout(&model, Drive::Curvature(case_gait(c)), &opts).unwrap();
        assert_eq!(traj.t.len(), recs.len());
        let mut worst = 0.0f64;
        for (k, r) in recs.iter().enumerate() {
            assert!((traj.t[k] - f(&r["t"])).abs() < 1e-12);
            let mut errs = vec![
                (traj.com[k][0] - f(&r["com"][0])).abs(),
                (traj.com[k][1] - f(&r["com"][1])).abs(),
                (traj.heading[k] - f(&r["heading"])).abs(),
            ];
            for i in 0..n {
                errs.push((traj.theta[k * n + i] - f(&r["theta"][i])).abs());
                errs.push((traj.links[k * n + i][0] - f(&r["links"][i][0])).abs());
                errs.push((traj.links[k * n + i][1] - f(&r["links"][i][1])).abs());
            }
            worst = worst.max(errs.into_iter().fold(0.0, f64::max));
        }
        println!("{} with {} dt={dt}: max error {worst:.3e}", c["name"], solver.name());
        assert!(
            worst < tol,
            "{}: max error {worst:e} >= {tol:e} ({})",
            c["name"],
            path.display()
        );
    }
}

#[test]
fn test_vectors_rk4() {
    // README "Tests": "reproduced to ... 3e-12 (rk4)"; measured 3.4e-12 (n4_complete_biased)
    check(Solver::Rk4, 2e-5, 1e-11);
}

#[test]
fn test_vectors_dopri5() {
    // README "Tests": "reproduced to 4e-13 (dopri5)"; measured 4.2e-13 (n4_complete_biased)
    check(
        Solver::Dopri5 {
            rtol: 1e-10,
            atol: 1e-12,
        },
        1e-2,
        1e-12,
    );
}

#[test]
fn test_vectors_implicit_is_second_order_close() {
    // the implicit solver is BDF2, second order; at 1e-5 s it is within 7.7e-8 of the
    // vectors (n6_simplified), asserted within 2.6x
    check(Solver::Implicit, 1e-5, 2e-7);
}
