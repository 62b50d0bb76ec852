//! Edges of the environment core: outputs are finite or flagged, and the model
//! ranges keep them finite.

use softsnake::env::batch::{Actions, Batch, StepBuffers};
use softsnake::env::scene::Scene;
use softsnake::SnakeModel;

fn scene_of(m: SnakeModel) -> Scene {
    let mut scene = Scene {
        preset: None,
        model: Some(m),
        ..Scene::default()
    };
    scene.randomize.enabled = false;
    scene
}

#[test]
fn time_constants_so_small_that_the_rates_overflow_are_refused_by_name() {
    // tau2 = 1e-40 s once gave curvature rates beyond f32 in the observation
    let mut m = SnakeModel::paper_simulation();
    m.actuator.tau2 = 1e-40;
    let e = Batch::new(scene_of(m), 8, 0, Some(1)).unwrap_err().to_string();
    assert!(e.contains("`actuator.tau2`") && e.contains("[0.0001, 100]"), "{e}");
}

#[test]
fn the_fastest_actuator_the_model_accepts_steps_with_finite_outputs() {
    // both time constants at the lower end of their range, a segment at the
    // shortest length: the curvature rates are largest, and still finite
    let mut m = SnakeModel::paper_simulation();
    m.actuator.tau1 = 1e-4;
    m.actuator.tau2 = 1e-4;
    let n = 8;
    let mut b = Batch::new(scene_of(m), n, 0, Some(1)).unwrap();
    let mut buf = StepBuffers::new(&b);
    for k in 0..20 {
        // one chamber of each segment, alternating sides
        let a: Vec<u8> = (0..n * b.action_dim()).map(|i| u8::from((i + k) % 2 == 0)).collect();
        b.step(Actions::Valves(&a), buf.outputs()).unwrap();
        assert!(buf.obs.iter().all(|v| v.is_finite()), "a non-finite observation");
        assert!(buf.reward.iter().all(|v| v.is_finite()), "a non-finite reward");
        assert!(buf.failure.iter().all(|&f| f == 0), "a numerical failure");
    }
    assert_eq!(b.failures(), 0);
}
