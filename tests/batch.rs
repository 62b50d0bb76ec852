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

/// How a run's batch steps: on one thread; split over `t` threads in fixed
/// chunks, one per thread (forced, whatever this machine's CPUs: every thread
/// surely works), on rayon's pool or the spinning team; or as a user's batch of
/// two threads does, each thread taking items from the others' chunks as it can
/// (`Steal`, spinning or not), never left to the adaptive choice. Environment
/// variables have no say in any of them.
#[derive(Debug, Clone, Copy)]
enum Split {
    One,
    Pool(usize),
    Spin(usize),
    Steal { spin: bool },
}

/// Everything a run gave, per environment and step: observation, reward,
/// termination, truncation, final observation (of the steps that ended an
/// episode), reward terms and failure flag, as bits.
struct Run {
    per_env: Vec<Vec<u32>>,
    failures: u64,
    worked: u64,
}

/// Environments `first_env..first_env + n_envs` of one long batch, stepped
/// `steps` times, with environment 3 (if it is in the batch) failing at step 10.
fn run(n_envs: usize, first_env: usize, seed: u64, split: Split, steps: usize) -> Run {
    // 0.5 ms physics: each environment's step is long enough for every thread to
    // take part; 2 s episodes (40 steps): autoresets included
    let scene = Scene::from_toml("physics_dt = 0.0005\nepisode_seconds = 2.0\n[sensor_noise]\nkappa = 0.1").unwrap();
    let mut b = Batch::new(scene, n_envs, seed, Some(1)).unwrap();
    match split {
        Split::One => {}
        Split::Pool(t) => b.force_threads(t).unwrap(),
        Split::Spin(t) => {
            b.force_threads(t).unwrap();
            b.set_spin_wait(true);
            assert!(b.spin_wait());
        }
        Split::Steal { spin } => {
            b = Batch::new(b.scene().clone(), n_envs, seed, Some(2)).unwrap();
            b.set_adaptive_threads(false);
            b.set_spin_wait(spin);
        }
    }
    let d = b.obs_dim();
    let mut buf = StepBuffers::new(&b);
    let mut per_env = vec![Vec::new(); n_envs];
    for s in 0..steps {
        if s == 10 && (first_env..first_env + n_envs).contains(&3) {
            b.poison(3 - first_env).unwrap();
        }
        let a = actions(first_env, n_envs, b.action_dim(), s);
        b.step(Actions::Valves(&a), buf.outputs()).unwrap();
        for (e, rec) in per_env.iter_mut().enumerate() {
            let ended = buf.terminated[e] != 0 || buf.truncated[e] != 0;
            rec.extend(buf.obs[e * d..(e + 1) * d].iter().map(|x| x.to_bits()));
            rec.extend([
                buf.reward[e].to_bits(),
                buf.terminated[e].into(),
                buf.truncated[e].into(),
            ]);
            if ended {
                rec.extend(buf.final_obs[e * d..(e + 1) * d].iter().map(|x| x.to_bits()));
            }
            let nt = buf.terms.len() / n_envs;
            rec.extend(buf.terms[e * nt..(e + 1) * nt].iter().map(|x| x.to_bits()));
            rec.push(buf.failure[e].into());
        }
    }
    Run {
        per_env,
        failures: b.failures(),
        worked: b.threads_that_worked(),
    }
}

#[test]
fn results_are_bit_identical_for_any_thread_count_and_batch_split() {
    let steps = 50;
    let one = run(24, 0, 7, Split::One, steps);
    assert_eq!(one.failures, 1);
    let splits = [
        Split::Pool(2),
        Split::Pool(3),
        Split::Pool(8),
        Split::Spin(2),
        Split::Spin(3),
        Split::Spin(8),
        Split::Steal { spin: false },
        Split::Steal { spin: true },
    ];
    for split in splits {
        let r = run(24, 0, 7, split, steps);
        if let Split::Pool(t) | Split::Spin(t) = split {
            assert_eq!(
                r.worked.count_ones() as usize,
                t,
                "{split:?}: not every thread worked ({:b})",
                r.worked
            );
        }
        assert_eq!(r.failures, one.failures, "{split:?}");
        for e in 0..24 {
            assert!(r.per_env[e] == one.per_env[e], "{split:?}: environment {e} differs");
        }
    }
    // the same 24 environments as two batches of 9 and 15 (seeds 7 and 16), each
    // split over two threads
    for split in [Split::Pool(2), Split::Spin(2)] {
        let a = run(9, 0, 7, split, steps);
        let b = run(15, 9, 16, split, steps);
        assert_eq!((a.worked, b.worked), (0b11, 0b11), "{split:?}: a half did not split");
        assert_eq!(a.failures + b.failures, one.failures);
        for e in 0..24 {
            let split_env = if e < 9 { &a.per_env[e] } else { &b.per_env[e - 9] };
            assert!(
                *split_env == one.per_env[e],
                "{split:?}: environment {e} differs in the split batch"
            );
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
fn a_stopped_step_is_refused_after_until_the_whole_batch_is_reset() {
    use std::sync::atomic::AtomicBool;
    use std::sync::Arc;
    let mut b = Batch::new(Scene::default(), 8, 1, Some(1)).unwrap();
    let mut buf = StepBuffers::new(&b);
    let a = actions(0, 8, b.action_dim(), 0);
    b.set_stop(Some(Arc::new(AtomicBool::new(true))));
    let e = b.step(Actions::Valves(&a), buf.outputs()).unwrap_err();
    assert!(matches!(e, softsnake::SnakeError::Interrupted { .. }), "{e}");
    b.set_stop(None);
    let e = b.step(Actions::Valves(&a), buf.outputs()).unwrap_err().to_string();
    assert!(e.contains("interrupted") && e.contains("reset"), "{e}");
    // a reset of some environments is not enough
    let mask = [true, false, true, true, true, true, true, true];
    b.reset_where(softsnake::env::batch::ResetSeeds::Keep, Some(&mask), &mut buf.obs)
        .unwrap();
    assert!(b.step(Actions::Valves(&a), buf.outputs()).is_err());
    b.reset(Some(1), &mut buf.obs).unwrap();
    b.step(Actions::Valves(&a), buf.outputs()).unwrap();
    // and then it steps as a fresh batch of the same seed does
    let mut fresh = Batch::new(Scene::default(), 8, 1, Some(1)).unwrap();
    let mut fbuf = StepBuffers::new(&fresh);
    fresh.step(Actions::Valves(&a), fbuf.outputs()).unwrap();
    assert_eq!(buf.obs, fbuf.obs);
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
