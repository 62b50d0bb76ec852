//! Domain randomisation: the fabrication non-uniformities an episode's snake is
//! drawn with, and the seeded random stream of each environment.

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use crate::env::scene::RandomizeConfig;
use crate::model::params::{ActuatorKind, SnakeModel};

/// Splits a 64-bit seed into a well-mixed PCG state (SplitMix64).
pub(crate) fn rng_for(seed: u64) -> Pcg64 {
    let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut next = || {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut x = z;
        x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        x ^ (x >> 31)
    };
    let mut bytes = [0u8; 32];
    for chunk in bytes.chunks_mut(8) {
        chunk.copy_from_slice(&next().to_le_bytes());
    }
    Pcg64::from_seed(bytes)
}

/// Draws the episode's snake: the nominal one, or its randomised variant.
pub(crate) fn sample_model(base: &SnakeModel, r: &RandomizeConfig, rng: &mut Pcg64) -> SnakeModel {
    let mut spec = base.clone();
    if !r.enabled {
        return spec;
    }
    let n = spec.n_links;
    let n_seg = n - 1;
    let mut u = |w: f64| if w > 0.0 { rng.random_range(-w..=w) } else { 0.0 };
    let gain: Vec<f64> = (0..n_seg).map(|_| 1.0 + u(r.gain)).collect();
    let tau1: Vec<f64> = (0..n_seg).map(|_| 1.0 + u(r.tau)).collect();
    let tau2: Vec<f64> = (0..n_seg).map(|_| 1.0 + u(r.tau)).collect();
    let asym: Vec<f64> = (0..n_seg).map(|_| u(r.asymmetry)).collect();
    let per_seg: Vec<f64> = (0..n_seg).map(|_| u(r.offset_segment)).collect();
    let fric: Vec<f64> = (0..n).map(|_| 1.0 + u(r.friction_spread)).collect();
    let magnitude = if r.offset_common[1] > r.offset_common[0] {
        rng.random_range(r.offset_common[0]..=r.offset_common[1])
    } else {
        r.offset_common[0]
    };
    let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    let drag = if r.tail_drag > 0.0 {
        rng.random_range(0.0..=r.tail_drag)
    } else {
        0.0
    };
    let base_offset = |j: usize| spec.segments.offset.get(j).copied().unwrap_or(0.0);
    spec.segments.offset = (0..n_seg)
        .map(|j| base_offset(j) + sign * magnitude + per_seg[j])
        .collect();
    spec.segments.gain = gain;
    spec.segments.tau1_scale = tau1;
    spec.segments.tau2_scale = tau2;
    spec.segments.asymmetry = asym;
    spec.link_friction_scale = fric;
    spec.tail_drag += drag * spec.mass * spec.gravity;
    if spec.actuator.kind == ActuatorKind::Compliant {
        let base_scale = |j: usize| spec.segments.stiffness_scale.get(j).copied().unwrap_or(1.0);
        let w = r.stiffness;
        let scale: Vec<f64> = (0..n_seg)
            .map(|j| base_scale(j) * (1.0 + if w > 0.0 { rng.random_range(-w..=w) } else { 0.0 }))
            .collect();
        spec.segments.stiffness_scale = scale;
    }
    spec
}
