//! Cost of the exact-Coulomb implicit step: 30 s rollouts at a 1 ms step of the paper's
//! snake (serpentine gait and valve gait) and of a small, stiff valve-driven snake
//! (3 links of 5 mm, J = 1e-9 kg m^2), best of `repeats` runs each, with the number of
//! steps whose solve carried no KKT certificate.
//!
//! `cargo run --release --example coulomb_rollout [repeats]`

use softsnake::{rollout, Drive, FrictionLaw, Model, RolloutOptions, Serpentine, SnakeModel, Solver, SquareWaveValves};

fn main() {
    let repeats: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(5);
    let paper = SnakeModel {
        friction: FrictionLaw::Coulomb,
        ..SnakeModel::paper_simulation()
    };
    let small = SnakeModel {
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
    let cases = [
        (
            "paper, serpentine",
            paper.clone(),
            Drive::Curvature(Serpentine::paper()),
        ),
        (
            "paper, valves 0.7 Hz",
            paper,
            Drive::SquareWave(SquareWaveValves::new(0.7, 3.75)),
        ),
        (
            "small stiff, valves 0.05 Hz",
            small,
            Drive::SquareWave(SquareWaveValves::new(0.05, 3.7648713012698214)),
        ),
    ];
    let opts = RolloutOptions {
        duration: 30.0,
        dt: 1e-3,
        solver: Solver::Implicit,
        record_dt: 0.1,
    };
    for (name, spec, drive) in cases {
        let model = Model::new(spec).expect("model");
        let mut best = f64::INFINITY;
        let mut last = None;
        for _ in 0..repeats {
            let t0 = std::time::Instant::now();
            let tr = rollout(&model, drive.clone(), &opts).expect("rollout");
            best = best.min(t0.elapsed().as_secs_f64());
            last = Some(tr);
        }
        let tr = last.expect("at least one run");
        println!(
            "{name}: {} steps, best {:.1} ms ({:.3} us per step), {} uncertified",
            tr.steps,
            1e3 * best,
            1e6 * best / tr.steps as f64,
            tr.contact_uncertified
        );
    }
}
