//! Golden hashes: the core's outputs, bit for bit. Rollouts of every solver with
//! both friction laws, the periodic steady state of the valve gait (the Fig. 17
//! method), and 200 steps of every registered environment's scene with fixed
//! actions (observations, rewards, terminations, truncations, final observations,
//! reward terms and failure flags).
//!
//! A refactoring must leave every hash unchanged. A change that is meant to change
//! results rewrites the file on purpose: `SOFTSNAKE_BLESS=1 cargo test --test golden`
//! and a commit that says why. The Python side (`tests/python/test_golden.py`)
//! holds the bindings' outputs the same way.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use softsnake::env::batch::{Actions, Batch, StepBuffers};
use softsnake::env::scene::Scene;
use softsnake::{
    periodic_many, rollout, Drive, FrictionLaw, Model, PeriodicOptions, RolloutOptions, Serpentine, SnakeModel, Solver,
    SquareWaveValves, Trajectory,
};

/// FNV-1a, 64 bit: a stable hash of bytes (std's hashers are not stable across releases).
#[derive(Clone, Copy)]
struct Fnv(u64);

impl Fnv {
    fn new() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
    fn bytes(&mut self, b: &[u8]) {
        for &x in b {
            self.0 ^= u64::from(x);
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        }
    }
    fn f64s(&mut self, v: &[f64]) {
        for x in v {
            self.bytes(&x.to_bits().to_le_bytes());
        }
    }
    fn f32s(&mut self, v: &[f32]) {
        for x in v {
            self.bytes(&x.to_bits().to_le_bytes());
        }
    }
    fn u64(&mut self, x: u64) {
        self.bytes(&x.to_le_bytes());
    }
    fn hex(self) -> String {
        format!("{:016x}", self.0)
    }
}

fn trajectory_hash(tr: &Trajectory) -> String {
    let mut h = Fnv::new();
    h.u64(tr.n_links as u64);
    h.f64s(&tr.t);
    for v in [&tr.com, &tr.com_vel, &tr.links] {
        for p in v.iter() {
            h.f64s(p);
        }
    }
    for v in [
        &tr.heading,
        &tr.heading_rate,
        &tr.theta,
        &tr.kappa,
        &tr.kinetic_energy,
        &tr.angular_momentum,
    ] {
        h.f64s(v);
    }
    h.u64(tr.steps);
    h.u64(tr.rhs_evals);
    h.u64(tr.contact_uncertified);
    h.hex()
}

fn golden_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/golden_core.json")
}

fn rollout_hashes(out: &mut BTreeMap<String, String>) {
    let solvers = [
        ("euler", Solver::Euler, 2e-4),
        ("rk4", Solver::Rk4, 5e-4),
        (
            "dopri5",
            Solver::Dopri5 {
                rtol: 1e-8,
                atol: 1e-11,
            },
            1e-2,
        ),
        ("implicit", Solver::Implicit, 1e-3),
    ];
    let mut circling = Serpentine::paper();
    circling.bias = vec![0.5; 5];
    let drives = [
        ("serpentine", Drive::Curvature(Serpentine::paper())),
        ("circling", Drive::Curvature(circling)),
        ("valves", Drive::SquareWave(SquareWaveValves::new(0.5, 3.75))),
    ];
    for (preset, spec) in [
        ("paper_simulation", SnakeModel::paper_simulation()),
        ("paper_robot", SnakeModel::paper_robot()),
    ] {
        for law in [FrictionLaw::Tanh, FrictionLaw::Coulomb] {
            let mut s = spec.clone();
            s.friction = law;
            let model = Model::new(s).unwrap();
            for (solver_name, solver, dt) in solvers {
                if law == FrictionLaw::Coulomb && solver != Solver::Implicit {
                    continue;
                }
                for (drive_name, drive) in &drives {
                    if matches!(drive, Drive::Curvature(c) if !c.bias.is_empty()) && model.n_links() != 6 {
                        continue;
                    }
                    let opts = RolloutOptions {
                        duration: 3.0,
                        dt,
                        solver,
                        record_dt: 0.05,
                    };
                    let tr = rollout(&model, drive.clone(), &opts).unwrap();
                    let law_name = if law == FrictionLaw::Tanh { "tanh" } else { "coulomb" };
                    out.insert(
                        format!("rollout/{preset}/{law_name}/{solver_name}/{drive_name}"),
                        trajectory_hash(&tr),
                    );
                }
            }
        }
    }
}

fn periodic_hashes(out: &mut BTreeMap<String, String>) {
    let model = Model::new(SnakeModel::paper_simulation()).unwrap();
    let mut drives = Vec::new();
    for p in [3.125, 4.0625, 5.0] {
        for f in [0.16, 0.5, 0.82, 1.5] {
            drives.push(Drive::SquareWave(SquareWaveValves::new(f, p)));
        }
    }
    let opts = PeriodicOptions {
        dt: 5e-3,
        ..PeriodicOptions::default()
    };
    let res = periodic_many(&model, drives, &opts, Some(2)).unwrap();
    let mut h = Fnv::new();
    for r in res {
        let g = r.unwrap();
        h.f64s(&[g.period, g.speed, g.duration, g.residual, g.rotation]);
        h.f64s(&g.displacement);
        h.f64s(&g.displacement_body);
        h.u64(g.steps);
        h.u64(u64::from(g.converged));
    }
    out.insert("periodic/valve_grid".into(), h.hex());
}

/// Pseudo-random valve actions that depend only on (env, step, entry).
fn valve_actions(n: usize, a_dim: usize, step: usize) -> Vec<u8> {
    (0..n * a_dim)
        .map(|i| {
            let h = (i as u64 * 1_000_003 + step as u64 * 7919).wrapping_mul(0x9E37_79B9_7F4A_7C15);
            ((h >> 33) & 1) as u8
        })
        .collect()
}

fn gait_actions(n: usize, a_dim: usize, step: usize) -> Vec<f32> {
    (0..n * a_dim)
        .map(|i| {
            let h = (i as u64 * 1_000_003 + step as u64 * 7919).wrapping_mul(0x9E37_79B9_7F4A_7C15);
            ((h >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

fn scene_file(name: &str) -> String {
    softsnake::env::presets::scene_preset(name).unwrap().toml.to_string()
}

fn env_hashes(out: &mut BTreeMap<String, String>) {
    for name in ["straight", "goal", "speed", "straight_gait"] {
        // short episodes so that 200 steps cross several autoresets
        let text = format!(
            "episode_seconds = 3.0\n{}",
            scene_file(name).replace("episode_seconds", "#")
        );
        let scene = Scene::from_toml(&text).unwrap();
        let n = 6;
        let mut b = Batch::new(scene, n, 7, Some(2)).unwrap();
        let (d, a) = (b.obs_dim(), b.action_dim());
        let mut buf = StepBuffers::new(&b);
        b.reset(Some(7), &mut buf.obs).unwrap();
        let mut h = Fnv::new();
        h.f32s(&buf.obs);
        for step in 0..200 {
            let va;
            let ga;
            let actions = if b.scene().action_mode == softsnake::env::scene::ActionMode::Valves {
                va = valve_actions(n, a, step);
                Actions::Valves(&va)
            } else {
                ga = gait_actions(n, a, step);
                Actions::Gait(&ga)
            };
            b.step(actions, buf.outputs()).unwrap();
            h.f32s(&buf.obs);
            h.f32s(&buf.reward);
            h.bytes(&buf.terminated);
            h.bytes(&buf.truncated);
            for i in 0..n {
                if buf.terminated[i] != 0 || buf.truncated[i] != 0 {
                    h.f32s(&buf.final_obs[i * d..(i + 1) * d]);
                }
            }
            h.f32s(&buf.terms);
            h.bytes(&buf.failure);
        }
        h.u64(b.failures());
        out.insert(format!("env/{name}"), h.hex());
    }
}

fn compute() -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    rollout_hashes(&mut out);
    periodic_hashes(&mut out);
    env_hashes(&mut out);
    out
}

#[test]
fn outputs_are_bit_identical_to_the_golden_file() {
    let got = compute();
    let path = golden_path();
    if std::env::var_os("SOFTSNAKE_BLESS").is_some() {
        std::fs::write(&path, serde_json::to_string_pretty(&got).unwrap() + "\n").unwrap();
        println!("wrote {}", path.display());
        return;
    }
    let text = std::fs::read_to_string(&path).unwrap();
    let want: BTreeMap<String, String> = serde_json::from_str(&text).unwrap();
    let keys: Vec<_> = want.keys().collect();
    assert_eq!(
        got.keys().collect::<Vec<_>>(),
        keys,
        "the same cases as the golden file"
    );
    let changed: Vec<_> = got
        .iter()
        .filter(|(k, v)| want[*k] != **v)
        .map(|(k, _)| k.as_str())
        .collect();
    assert!(changed.is_empty(), "outputs changed: {changed:?}");
}
