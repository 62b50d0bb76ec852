//! Criterion benchmarks of the physics core: one right-hand-side evaluation, one
//! step of each solver, and a 30 s rollout of the paper's gait for each solver,
//! for the simplified (l1 = 0) and the complete (l1 > 0) model.
//!
//! `cargo bench --bench physics` (add `-- rollout` to run a subset).

use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion};
use softsnake::dynamics::body_rhs;
use softsnake::geometry::Shape;
use softsnake::ground::NoGround;
use softsnake::{rollout, Drive, Model, RolloutOptions, Serpentine, Simulator, SnakeModel, Solver};

fn models() -> Vec<(&'static str, Model)> {
    vec![
        ("simplified", Model::new(SnakeModel::paper_simulation()).unwrap()),
        ("complete", Model::new(SnakeModel::paper_robot()).unwrap()),
    ]
}

fn solvers() -> Vec<(&'static str, Solver, f64)> {
    vec![
        ("euler_dt1e-4", Solver::Euler, 1e-4),
        ("rk4_dt2e-4", Solver::Rk4, 2e-4),
        ("dopri5_rtol1e-6", Solver::Dopri5 { rtol: 1e-6, atol: 1e-9 }, 1e-2),
        ("implicit_dt1e-3", Solver::Implicit, 1e-3),
        ("implicit_dt1e-2", Solver::Implicit, 1e-2),
    ]
}

fn bench_rhs(c: &mut Criterion) {
    let mut g = c.benchmark_group("rhs");
    for (name, m) in models() {
        let n = m.n_links();
        let mut shape = Shape::new(n);
        let gait = Serpentine::paper();
        let (mut k, mut kd, mut kdd) = (vec![0.0; n - 1], vec![0.0; n - 1], vec![0.0; n - 1]);
        gait.eval(n, 0.7, &mut k, &mut kd, &mut kdd);
        let y = [0.01, 0.002, 0.1, 0.02, 0.001, 0.05];
        let mut dy = [0.0; 6];
        g.bench_function(BenchmarkId::new("body_rhs", name), |b| {
            b.iter(|| {
                body_rhs(&m, &NoGround, &mut shape, &k, &kd, &kdd, black_box(&y), &mut dy);
                black_box(dy[5])
            })
        });
    }
    g.finish();
}

fn bench_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("step");
    for (mname, m) in models() {
        for (sname, solver, dt) in solvers() {
            let mut sim = Simulator::new(m.clone(), Drive::Curvature(Serpentine::paper()), solver).unwrap();
            sim.advance(1.0, dt).unwrap();
            g.bench_function(BenchmarkId::new(sname, mname), |b| {
                b.iter(|| {
                    let t = sim.t();
                    sim.advance(t + dt, dt).unwrap();
                    black_box(sim.state()[0])
                })
            });
        }
    }
    g.finish();
}

fn bench_rollout(c: &mut Criterion) {
    let mut g = c.benchmark_group("rollout_30s");
    g.sample_size(10);
    for (mname, m) in models() {
        for (sname, solver, dt) in solvers() {
            let opts = RolloutOptions {
                duration: 30.0,
                dt,
                solver,
                record_dt: 0.1,
            };
            g.bench_function(BenchmarkId::new(sname, mname), |b| {
                b.iter(|| black_box(rollout(&m, Drive::Curvature(Serpentine::paper()), &opts).unwrap().com[300]))
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench_rhs, bench_step, bench_rollout);
criterion_main!(benches);
