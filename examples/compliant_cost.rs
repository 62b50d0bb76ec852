//! The cost of one right-hand-side evaluation of the compliant model against the
//! kinematic one, for snakes of N links (docs/model.md section 8.4):
//! `cargo run --release --example compliant_cost`. Each case runs rk4 on the
//! paper's floor under the square-wave valve gait and reports the wall time per
//! evaluation (the median of five runs).

use softsnake::{ActuatorKind, Drive, Model, Simulator, SnakeModel, Solver, SquareWaveValves};

fn per_eval(spec: &SnakeModel, steps: usize) -> f64 {
    let mut times = Vec::new();
    for _ in 0..5 {
        let model = Model::new(spec.clone()).expect("model");
        let drive = Drive::SquareWave(SquareWaveValves::new(0.5, 3.75));
        let mut sim = Simulator::new(model, drive, Solver::Rk4).expect("simulator");
        let h = 2e-5;
        let t0 = std::time::Instant::now();
        sim.advance(steps as f64 * h, h).expect("advance");
        times.push(t0.elapsed().as_secs_f64() / sim.rhs_evals() as f64);
    }
    times.sort_by(f64::total_cmp);
    times[2]
}

fn main() {
    println!("| N | kinematic, ns/eval | compliant, ns/eval | ratio |");
    println!("| --- | --- | --- | --- |");
    for n in [5usize, 10, 20, 40, 64] {
        let mut spec = SnakeModel::paper_robot();
        spec.n_links = n;
        let kinematic = per_eval(&spec, 20_000);
        spec.actuator.kind = ActuatorKind::Compliant;
        let compliant = per_eval(&spec, 20_000);
        println!(
            "| {n} | {:.0} | {:.0} | {:.1} |",
            kinematic * 1e9,
            compliant * 1e9,
            compliant / kinematic
        );
    }
}
