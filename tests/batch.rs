//! The vectorised environment core: determinism across threads and batch
//! splits, isolation of a numerical failure, the circling drift of randomised
//! snakes, and input checks.

use softsnake::env::batch::{Actions, Batch, StepBuffers};
use softsnake::env::scene::Scene;
use softsnake::SquareWaveValves;

/// Pseudo-random valve actions that depend only on (env, step).
fn actions(first_env: usize, n: usize, a_dim: usize, step: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(n * a_dim);
    for e in first_env..first_env + n {
        for k in 0..a_dim {
            let h =
                (e as u64 * 1_000_003 + step as u64 * 7919 + k as u64 * 104_729).wrapping_mul(0x9E37_79B9_7F4A_7C15);
            out.push(((h >> 33) & 1) as u8);
        }
    }
    out
}

fn run(n_envs: usize, first_env: usize, seed: u64, threads: Option<usize>, steps: usize) -> (Vec<f32>, Vec<f32>) {
    run_with(n_envs, first_env, seed, threads, steps, false)
}

fn run_with(
    n_envs: usize,
    first_env: usize,
    seed: u64,
    threads: Option<usize>,
    steps: usize,
    spin_wait: bool,
) -> (Vec<f32>, Vec<f32>) {
    let scene = Scene::from_toml("episode_seconds = 2.0\n[sensor_noise]\nkappa = 0.1").unwrap();
    let mut b = Batch::new(scene, n_envs, seed, threads).unwrap();
    b.set_spin_wait(spin_wait);
    assert_eq!(b.spin_wait(), spin_wait && threads != Some(1));
    let mut buf = StepBuffers::new(&b);
    let (mut all_obs, mut all_rew) = (Vec::new(), Vec::new());
    for s in 0..steps {
        let a = actions(first_env, n_envs, b.action_dim(), s);
        b.step(Actions::Valves(&a), buf.outputs()).unwrap();
        all_obs.extend_from_slice(&buf.obs);
        all_rew.extend_from_slice(&buf.reward);
    }
    (all_obs, all_rew)
}

#[test]
fn results_are_bit_identical_for_any_thread_count_and_batch_split() {
    let steps = 50; // crosses an episode end (2 s = 40 steps): autoreset included
    let (o1, r1) = run(12, 0, 7, Some(1), steps);
    for threads in [Some(2), Some(8), None] {
        let (o, r) = run(12, 0, 7, threads, steps);
        assert!(o == o1 && r == r1, "threads {threads:?} differ");
        // the spinning helpers split the batch into contiguous chunks instead
        let (o, r) = run_with(12, 0, 7, threads, steps, true);
        assert!(o == o1 && r == r1, "threads {threads:?} with spin_wait differ");
    }
    // the same 12 environments as two batches of 5 and 7 (seeds 7 and 12)
    let (oa, ra) = run(5, 0, 7, Some(2), steps);
    let (ob, rb) = run(7, 5, 12, Some(2), steps);
    let d = o1.len() / (12 * steps);
    for s in 0..steps {
        let row = |o: &Vec<f32>, n: usize, e: usize| o[(s * n + e) * d..(s * n + e + 1) * d].to_vec();
        for e in 0..12 {
            let (split_obs, split_rew) = if e < 5 {
                (row(&oa, 5, e), ra[s * 5 + e])
            } else {
                (row(&ob, 7, e - 5), rb[s * 7 + e - 5])
            };
            assert_eq!(row(&o1, 12, e), split_obs, "env {e} step {s}");
            assert_eq!(r1[s * 12 + e], split_rew);
        }
    }
}

#[test]
fn a_numerical_failure_resets_only_its_environment() {
    let scene = Scene::default();
    let mut a = Batch::new(scene.clone(), 6, 3, Some(2)).unwrap();
    let mut b = Batch::new(scene, 6, 3, Some(2)).unwrap();
    let (mut ba, mut bb) = (StepBuffers::new(&a), StepBuffers::new(&b));
    for s in 0..30 {
        if s == 10 {
            b.poison(4).unwrap();
        }
        let act = actions(0, 6, a.action_dim(), s);
        a.step(Actions::Valves(&act), ba.outputs()).unwrap();
        b.step(Actions::Valves(&act), bb.outputs()).unwrap();
        let d = a.obs_dim();
        for e in 0..6 {
            if e == 4 && s >= 10 {
                continue;
            }
            assert_eq!(
                ba.obs[e * d..(e + 1) * d],
                bb.obs[e * d..(e + 1) * d],
                "env {e} step {s}"
            );
        }
        assert_eq!(bb.failure[4], u8::from(s == 10));
        if s == 10 {
            assert_eq!(bb.terminated[4], 1);
            assert!(bb.obs.iter().all(|v| v.is_finite()) && bb.final_obs[4 * d..5 * d].iter().all(|v| v.is_finite()));
        }
    }
    assert_eq!(b.failures(), 1);
    assert_eq!(a.failures(), 0);
}

/// The open-loop square-wave valve gait as batch actions.
fn square_wave_actions(n_links: usize, t: f64, f: f64) -> Vec<u8> {
    let g = SquareWaveValves::new(f, 3.75);
    let mut v = vec![0.0; 2 * (n_links - 1)];
    g.valves_at(n_links, t, &mut v);
    v.into_iter().map(|x| x as u8).collect()
}

#[test]
fn randomised_snakes_circle_under_the_open_loop_gait_and_the_nominal_one_does_not() {
    // heading rate and speed under the paper's 1/3 Hz square wave over 30 s
    let measure = |scene: &str, n: usize| -> Vec<(f64, f64)> {
        let scene = Scene::from_toml(scene).unwrap();
        let mut b = Batch::new(scene, n, 11, None).unwrap();
        let mut buf = StepBuffers::new(&b);
        let n_links = b.base_model().n_links;
        let period = b.scene().control_period;
        let mut heading0 = vec![0.0; n];
        let mut com0 = vec![[0.0; 2]; n];
        for s in 0..600 {
            let t = (s as f64 + 0.5) * period;
            let a: Vec<u8> = (0..n)
                .flat_map(|_| square_wave_actions(n_links, t, 1.0 / 3.0))
                .collect();
            b.step(Actions::Valves(&a), buf.outputs()).unwrap();
            // measure over whole gait periods (3 s): from t = 3 s to t = 27 s
            if s == 59 {
                for e in 0..n {
                    let r = b.render_state(e).unwrap();
                    heading0[e] = r.heading;
                    com0[e] = r.com;
                }
            }
            if s == 539 {
                return (0..n)
                    .map(|e| {
                        let r = b.render_state(e).unwrap();
                        let dt = (539 - 59) as f64 * period;
                        let rate = (r.heading - heading0[e]) / dt;
                        let chord = ((r.com[0] - com0[e][0]).powi(2) + (r.com[1] - com0[e][1]).powi(2)).sqrt();
                        (rate, chord)
                    })
                    .collect();
            }
        }
        unreachable!()
    };
    let nominal = measure("[randomize]\nenabled = false", 1);
    assert!(
        nominal[0].0.abs() < 1e-6,
        "the nominal snake goes straight: {:?}",
        nominal[0]
    );
    let body = 0.1;
    let speed_nominal = nominal[0].1 / 24.0;
    let random = measure("", 24);
    let mut radii: Vec<f64> = random
        .iter()
        .map(|(rate, _)| speed_nominal / rate.abs() / body)
        .collect();
    radii.sort_by(f64::total_cmp);
    println!("circling radius in body lengths (nominal speed / turn rate): {radii:.1?}");
    // the README (domain randomisation and the Tests section): "radii of 4.6 to 37.4
    // body lengths" over the 24 snakes, each end asserted to its stated digit
    let (tightest, widest) = (radii[0], radii[radii.len() - 1]);
    assert!(
        (tightest - 4.6).abs() < 0.1,
        "the tightest circle is {tightest:.3} body lengths, the README states 4.6: {radii:?}"
    );
    assert!(
        (widest - 37.4).abs() < 0.1,
        "the widest circle is {widest:.3} body lengths, the README states 37.4: {radii:?}"
    );
}

#[test]
fn bad_actions_and_buffers_are_rejected_with_names() {
    let mut b = Batch::new(Scene::default(), 2, 0, Some(1)).unwrap();
    let mut buf = StepBuffers::new(&b);
    let e = b.step(Actions::Valves(&[0; 3]), buf.outputs()).unwrap_err().to_string();
    assert!(e.contains("actions"), "{e}");
    let mut a = vec![0u8; 16];
    a[9] = 2;
    let e = b.step(Actions::Valves(&a), buf.outputs()).unwrap_err().to_string();
    assert!(e.contains("actions[1, 1]"), "{e}");
    let e = b
        .step(Actions::Gait(&[0.0; 18]), buf.outputs())
        .unwrap_err()
        .to_string();
    assert!(e.contains("action_mode"), "{e}");
    let mut g = Batch::new(Scene::from_toml("action_mode = \"gait\"").unwrap(), 2, 0, Some(1)).unwrap();
    let mut gbuf = StepBuffers::new(&g);
    let mut ga = vec![0.0f32; 18];
    ga[4] = f32::NAN;
    let e = g.step(Actions::Gait(&ga), gbuf.outputs()).unwrap_err().to_string();
    assert!(e.contains("actions[0, 4]"), "{e}");
    assert!(Batch::new(Scene::default(), 0, 0, None)
        .unwrap_err()
        .to_string()
        .contains("num_envs"));
    assert!(Batch::new(Scene::default(), 1, 0, Some(0))
        .unwrap_err()
        .to_string()
        .contains("num_threads"));
}

#[test]
fn gait_mode_moves_the_snake_and_its_bias_steers() {
    let scene = Scene::from_toml("action_mode = \"gait\"\n[randomize]\nenabled = false").unwrap();
    let mut b = Batch::new(scene, 3, 0, Some(1)).unwrap();
    let mut buf = StepBuffers::new(&b);
    let a_dim = b.action_dim();
    // frequency action -0.5 (0.45 Hz), full duty, bias 0 / +0.5 / -0.5
    let mut a = vec![0.0f32; 3 * a_dim];
    for e in 0..3 {
        a[e * a_dim] = -0.5;
        for j in 0..4 {
            a[e * a_dim + 1 + j] = [0.0, 0.5, -0.5][e];
            a[e * a_dim + 5 + j] = 1.0;
        }
    }
    for _ in 0..400 {
        b.step(Actions::Gait(&a), buf.outputs()).unwrap();
    }
    let h: Vec<f64> = (0..3).map(|e| b.render_state(e).unwrap().heading).collect();
    let x = b.render_state(0).unwrap().com[0];
    println!("gait mode: x {x} m, headings {h:?}");
    assert!(x > 0.2, "{x}");
    // the heading swings within a gait cycle; unbiased it stays near 0
    assert!(h[0].abs() < 0.15, "{h:?}");
    assert!(h[1] > 1.0 && h[2] < -1.0, "{h:?}");
}

#[test]
fn friction_patches_change_the_ground_and_a_neutral_patch_changes_nothing() {
    let run_scene = |extra: &str| -> f64 {
        let scene = Scene::from_toml(&format!("[randomize]\nenabled = false\n{extra}")).unwrap();
        let mut b = Batch::new(scene, 1, 0, Some(1)).unwrap();
        let mut buf = StepBuffers::new(&b);
        for s in 0..400 {
            let a = square_wave_actions(5, (s as f64 + 0.5) * 0.05, 0.7);
            b.step(Actions::Valves(&a), buf.outputs()).unwrap();
        }
        b.render_state(0).unwrap().com[0]
    };
    let plain = run_scene("");
    let neutral = run_scene("[[friction_patches]]\nmin = [-10.0, -10.0]\nmax = [10.0, 10.0]\nmu_scale = 1.0");
    assert_eq!(
        plain, neutral,
        "a patch with mu_scale 1 is the plain ground, bit for bit"
    );
    // slippery ground ahead: wheels lose their grip there and the snake stalls
    let ice = run_scene("[[friction_patches]]\nmin = [0.15, -10.0]\nmax = [10.0, 10.0]\nmu_scale = 0.0");
    println!("x after 20 s: plain {plain} m, ice beyond 0.15 m {ice} m");
    assert!(plain > 0.5 && ice < 0.3, "{plain} {ice}");
    let e = Scene::from_toml("[[friction_patches]]\nmin = [1.0, 0.0]\nmax = [0.0, 1.0]\nmu_scale = 1.0").unwrap_err();
    assert!(e.to_string().contains("friction_patches[0]"), "{e}");
}

#[test]
fn the_autoreset_modes_give_the_same_episodes_and_the_time_limit_truncates() {
    use softsnake::env::batch::{Autoreset, ResetSeeds};
    // 5-step episodes with sensor noise: every observation draws from the stream
    let scene = Scene::from_toml("episode_seconds = 0.25\n[sensor_noise]\nkappa = 0.1").unwrap();
    let make = |mode| {
        let mut b = Batch::new(scene.clone(), 2, 3, Some(1)).unwrap();
        b.set_autoreset(mode);
        b
    };
    let (mut same, mut next, mut off) = (
        make(Autoreset::SameStep),
        make(Autoreset::NextStep),
        make(Autoreset::Disabled),
    );
    let (mut bs, mut bn, mut bd) = (StepBuffers::new(&same), StepBuffers::new(&next), StepBuffers::new(&off));
    let d = same.obs_dim();
    let mut k = 0;
    for s in 0..5 {
        let a = actions(0, 2, 8, s);
        same.step(Actions::Valves(&a), bs.outputs()).unwrap();
        next.step(Actions::Valves(&a), bn.outputs()).unwrap();
        off.step(Actions::Valves(&a), bd.outputs()).unwrap();
        k += 1;
        // the ended episode's last observation is the same in every mode
        assert_eq!(bn.reward, bs.reward);
        assert_eq!(bd.obs, if s < 4 { bs.obs.clone() } else { bs.final_obs.clone() });
        assert_eq!(bn.obs, bd.obs);
    }
    assert_eq!(bs.truncated, vec![1, 1]);
    assert_eq!(bn.truncated, vec![1, 1]);
    // next-step: the step after the end starts the next episode, ignoring the action
    next.step(Actions::Valves(&actions(0, 2, 8, 99)), bn.outputs()).unwrap();
    assert_eq!(
        bn.obs, bs.obs,
        "the next episode's first observation, as same-step gave it"
    );
    assert_eq!(
        (bn.reward.clone(), bn.terminated.clone(), bn.truncated.clone()),
        (vec![0.0; 2], vec![0; 2], vec![0; 2])
    );
    assert!(bn.terms.iter().all(|&t| t == 0.0));
    // disabled: refused until reset, by name
    let e = off
        .step(Actions::Valves(&actions(0, 2, 8, k)), bd.outputs())
        .unwrap_err();
    assert!(e.to_string().contains("environment 0, whose episode ended"), "{e}");
    let mut first = vec![0.0f32; 2 * d];
    off.reset_where(ResetSeeds::Keep, Some(&[true, true]), &mut first)
        .unwrap();
    assert_eq!(first, bs.obs);
    // the same episodes go on in all three
    let a = actions(0, 2, 8, k);
    same.step(Actions::Valves(&a), bs.outputs()).unwrap();
    next.step(Actions::Valves(&a), bn.outputs()).unwrap();
    off.step(Actions::Valves(&a), bd.outputs()).unwrap();
    assert!(bs.obs == bn.obs && bn.obs == bd.obs && bs.reward == bd.reward);

    // a TimeLimit of 3 steps truncates before the scene's 5
    let mut limited = make(Autoreset::SameStep);
    limited.set_max_episode_steps(Some(3)).unwrap();
    assert_eq!(limited.max_episode_steps(), Some(3));
    let mut bl = StepBuffers::new(&limited);
    for s in 0..3 {
        limited
            .step(Actions::Valves(&actions(0, 2, 8, s)), bl.outputs())
            .unwrap();
        assert_eq!(bl.truncated, vec![u8::from(s == 2); 2]);
    }
    let e = limited.set_max_episode_steps(Some(0)).unwrap_err();
    assert!(e.to_string().contains("max_episode_steps"), "{e}");
    assert_eq!(Autoreset::from_name("NextStep").unwrap(), Autoreset::NextStep);
    let e = Autoreset::from_name("next").unwrap_err();
    assert!(e.to_string().contains("one of NextStep, SameStep, Disabled"), "{e}");
}
