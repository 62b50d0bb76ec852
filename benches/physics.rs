//! Criterion benchmarks of the physics core: one right-hand-side evaluation, one
//! step of each solver, and a 30 s rollout of the paper's gait for each solver,
//! for the simplified (l1 = 0) and the complete (l1 > 0) model.
//!
//! `cargo bench --bench physics` (add `-- rollout` to run a subset).

use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion};
use softsnake::model::geometry::{CurvatureJets, Shape};
use softsnake::model::ground::NoGround;
use softsnake::solver::dynamics::body_rhs;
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
                let jets = CurvatureJets {
                    kappa: &k,
                    kappa_dot: &kd,
                    kappa_ddot: &kdd,
                };
                body_rhs(&m, &NoGround, &mut shape, &jets, black_box(&y), &mut dy);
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

/// What a scene's optional features cost: 64 snakes, one thread, one control
/// period (the default scene's physics steps) per iteration, against the core
/// alone (64 simulators advanced with the same valves and steps, no observations
/// or rewards).
fn bench_scene_cost(c: &mut Criterion) {
    use softsnake::env::batch::{Actions, Batch, StepOutputs};
    use softsnake::env::scene::Scene;
    let n = 64;
    let mut g = c.benchmark_group("scene_cost_64_envs");
    let valves: Vec<u8> = (0..n * 8).map(|i| ((i / 8 + i % 8) % 2) as u8).collect();
    // the core alone
    let model = Model::new(SnakeModel::paper_simulation()).unwrap();
    let mut sims: Vec<Simulator> = (0..n)
        .map(|_| Simulator::new(model.clone(), Drive::HeldValves { pressure: 3.75 }, Solver::Implicit).unwrap())
        .collect();
    let vf: Vec<f64> = valves.iter().map(|&v| f64::from(v)).collect();
    let default_scene = Scene::default();
    let substeps = default_scene.substeps();
    let h = default_scene.control_period / substeps as f64;
    g.bench_function("core_alone", |b| {
        b.iter(|| {
            for (i, s) in sims.iter_mut().enumerate() {
                s.set_valves(&vf[i * 8..(i + 1) * 8]).unwrap();
                let t = s.t();
                for k in 1..=substeps {
                    s.advance(t + h * k as f64, h).unwrap();
                }
            }
            black_box(sims[0].state()[0])
        })
    });
    let scenes = [
        ("bare", "episode_seconds = 1e4\n[randomize]\nenabled = false"),
        (
            "bare_one_obs_group",
            "observations = [\"kappa\"]\nepisode_seconds = 1e4\n[randomize]\nenabled = false",
        ),
        ("randomised", "episode_seconds = 1e4"),
        (
            "all_features",
            "episode_seconds = 1e4\n[sensor_noise]\nkappa = 0.5\nvelocity = 0.001\n[arena]\nradius = 100.0\n\
             [[friction_patches]]\nmin = [0.1, -1.0]\nmax = [0.5, 1.0]\nmu_scale = 0.8",
        ),
        (
            "complete_model",
            "preset = \"paper_robot\"\nepisode_seconds = 1e4\n[randomize]\nenabled = false",
        ),
    ];
    for (name, toml) in scenes {
        let mut batch = Batch::new(Scene::from_toml(toml).unwrap(), n, 0, Some(1)).unwrap();
        let d = batch.obs_dim();
        let (mut o, mut r, mut te, mut tr, mut fo, mut tm, mut fa) = (
            vec![0f32; n * d],
            vec![0f32; n],
            vec![0u8; n],
            vec![0u8; n],
            vec![0f32; n * d],
            vec![0f32; n * 5],
            vec![0u8; n],
        );
        g.bench_function(name, |b| {
            b.iter(|| {
                let out = StepOutputs {
                    obs: &mut o,
                    reward: &mut r,
                    terminated: &mut te,
                    truncated: &mut tr,
                    final_obs: &mut fo,
                    terms: &mut tm,
                    failure: &mut fa,
                };
                batch.step(Actions::Valves(&valves), out).unwrap();
                black_box(r[0])
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench_rhs, bench_step, bench_rollout, bench_scene_cost);
criterion_main!(benches);
