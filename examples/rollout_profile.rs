//! One square-wave valve rollout, for profiling the rollout path
//! (`valgrind --tool=callgrind target/release/examples/rollout_profile 5 0.005 1.0`:
//! duration s, step s, frequency Hz).

use softsnake::{rollout, Drive, Model, RolloutOptions, SnakeModel, Solver, SquareWaveValves};

fn main() {
    let args: Vec<f64> = std::env::args().skip(1).filter_map(|s| s.parse().ok()).collect();
    let (duration, dt, freq) = (
        args.first().copied().unwrap_or(5.0),
        args.get(1).copied().unwrap_or(0.005),
        args.get(2).copied().unwrap_or(0.7),
    );
    let model = Model::new(SnakeModel::paper_simulation()).expect("model");
    let opts = RolloutOptions {
        duration,
        dt,
        solver: Solver::Implicit,
        record_dt: 0.05,
    };
    let t0 = std::time::Instant::now();
    let tr = rollout(&model, Drive::SquareWave(SquareWaveValves::new(freq, 3.75)), &opts).expect("rollout");
    let s = t0.elapsed().as_secs_f64();
    println!(
        "{} steps, {:.2} us per step, CoM {:?}",
        tr.steps,
        1e6 * s / tr.steps as f64,
        tr.com.last()
    );
}
