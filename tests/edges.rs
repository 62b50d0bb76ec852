//! Edges of the environment core: outputs are finite or flagged.

use softsnake::env::batch::{Actions, Batch, StepBuffers};
use softsnake::env::scene::Scene;
use softsnake::SnakeModel;

#[test]
fn outputs_that_overflow_are_a_flagged_numerical_failure_never_a_silent_infinity() {
    // a near-zero curvature time constant: the state stays finite, the curvature
    // rates in the observation overflow to infinity in f32
    let mut m = SnakeModel::paper_simulation();
    m.actuator.tau2 = 1e-40;
    let mut scene = Scene {
        preset: None,
        model: Some(m),
        ..Scene::default()
    };
    scene.randomize.enabled = false;
    let n = 8;
    let mut b = Batch::new(scene, n, 0, Some(1)).unwrap();
    let mut buf = StepBuffers::new(&b);
    let mut flagged = 0;
    for k in 0..20 {
        // one chamber of each segment, alternating sides
        let a: Vec<u8> = (0..n * b.action_dim()).map(|i| u8::from((i + k) % 2 == 0)).collect();
        b.step(Actions::Valves(&a), buf.outputs()).unwrap();
        assert!(buf.obs.iter().all(|v| v.is_finite()), "a non-finite observation");
        assert!(buf.reward.iter().all(|v| v.is_finite()), "a non-finite reward");
        flagged += buf.failure.iter().filter(|&&f| f != 0).count();
    }
    assert!(flagged > 0, "the overflow was flagged");
    assert_eq!(b.failures(), flagged as u64, "and counted");
}
