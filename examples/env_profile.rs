//! Steps a batch of environments with pseudo-random valve actions, for profiling
//! (`valgrind --tool=callgrind target/release/examples/env_profile 64 200 0.005`).
//! With `ACTIONS=FILE` the valve actions come from FILE instead: raw bytes (0/1),
//! `n` x 2(N-1) per step, replayed cyclically (e.g. a trained policy's actions,
//! saved with numpy's `tofile`).

use softsnake::env::batch::{Actions, Batch, StepOutputs};
use softsnake::env::scene::Scene;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(64);
    let steps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(200);
    let dt: f64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(0.005);
    let extra = std::env::var("SCENE_EXTRA").unwrap_or_default().replace("\\n", "\n");
    let scene = Scene::from_toml(&format!("physics_dt = {dt}\n{extra}")).expect("scene");
    let mut b = Batch::new(scene, n, 0, Some(1)).expect("batch");
    let (d, a) = (b.obs_dim(), b.action_dim());
    let mut obs = vec![0f32; n * d];
    let mut fo = vec![0f32; n * d];
    let (mut rew, mut terms) = (vec![0f32; n], vec![0f32; n * 5]);
    let (mut te, mut tr, mut fa) = (vec![0u8; n], vec![0u8; n], vec![0u8; n]);
    b.reset(Some(0), &mut obs).expect("reset");
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut act = vec![0u8; n * a];
    let replay = std::env::var("ACTIONS")
        .ok()
        .map(|f| std::fs::read(&f).unwrap_or_else(|e| panic!("reading ACTIONS={f}: {e}")));
    if let Some(r) = &replay {
        assert!(
            r.len() >= n * a && r.len() % (n * a) == 0,
            "ACTIONS holds {} bytes: not a whole number of steps of {n} x {a}",
            r.len()
        );
    }
    let t0 = std::time::Instant::now();
    for k in 0..steps {
        if let Some(r) = &replay {
            let per = n * a;
            let at = (k * per) % r.len();
            act.copy_from_slice(&r[at..at + per]);
        } else {
            for v in act.iter_mut() {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                *v = (state >> 63) as u8;
            }
        }
        let out = StepOutputs {
            obs: &mut obs,
            reward: &mut rew,
            terminated: &mut te,
            truncated: &mut tr,
            final_obs: &mut fo,
            terms: &mut terms,
            failure: &mut fa,
        };
        b.step(Actions::Valves(&act), out).expect("step");
    }
    let s = t0.elapsed().as_secs_f64();
    println!(
        "{:.0} env-steps/s ({:.2} us per env-step)",
        (n * steps) as f64 / s,
        1e6 * s / (n * steps) as f64
    );
}
