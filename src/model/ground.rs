//! The ground: optional friction patches (a rug, a slippery tile) that scale the
//! friction of the links standing on them. A scene without patches uses
//! [`NoGround`], which the compiler folds away: it costs nothing in the loop.

use serde::{Deserialize, Serialize};

use crate::error::{check_finite, check_range, Result, SnakeError};

/// Per-position friction multiplier.
pub trait FrictionField {
    /// Multiplier of both friction factors at world position `(x, y)`, m.
    fn scale(&self, x: f64, y: f64) -> f64;
}

/// Uniform ground (multiplier 1 everywhere).
#[derive(Debug, Clone, Copy, Default)]
pub struct NoGround;

impl FrictionField for NoGround {
    #[inline(always)]
    fn scale(&self, _x: f64, _y: f64) -> f64 {
        1.0
    }
}

/// An axis-aligned rectangle of ground with its own friction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrictionPatch {
    /// Lower-left corner, m (world frame; the snake starts at the origin heading +x).
    pub min: [f64; 2],
    /// Upper-right corner, m.
    pub max: [f64; 2],
    /// Multiplier of both friction factors on the patch.
    pub mu_scale: f64,
}

/// Friction patches; where they overlap, the last one listed wins.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Ground {
    patches: Vec<FrictionPatch>,
}

impl Ground {
    /// Validates the patches (finite corners, min < max, scale in [0, 100]).
    pub fn new(patches: Vec<FrictionPatch>) -> Result<Self> {
        for (i, p) in patches.iter().enumerate() {
            for (k, v) in p.min.iter().chain(p.max.iter()).enumerate() {
                check_finite(
                    &format!("friction_patches[{i}].{}", if k < 2 { "min" } else { "max" }),
                    *v,
                )?;
            }
            if !(p.min[0] < p.max[0] && p.min[1] < p.max[1]) {
                return Err(SnakeError::invalid(
                    format!("friction_patches[{i}]"),
                    format!("min {:?}, max {:?}", p.min, p.max),
                    "min < max in both coordinates",
                ));
            }
            check_range(&format!("friction_patches[{i}].mu_scale"), p.mu_scale, 0.0, 100.0)?;
        }
        Ok(Ground { patches })
    }

    /// The patches.
    pub fn patches(&self) -> &[FrictionPatch] {
        &self.patches
    }
}

impl FrictionField for Ground {
    #[inline]
    fn scale(&self, x: f64, y: f64) -> f64 {
        let mut s = 1.0;
        for p in &self.patches {
            if x >= p.min[0] && x < p.max[0] && y >= p.min[1] && y < p.max[1] {
                s = p.mu_scale;
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patches_scale_friction_where_they_lie_and_bad_ones_are_named() {
        let g = Ground::new(vec![
            FrictionPatch {
                min: [0.0, -1.0],
                max: [1.0, 1.0],
                mu_scale: 0.5,
            },
            FrictionPatch {
                min: [0.5, -1.0],
                max: [2.0, 1.0],
                mu_scale: 2.0,
            },
        ])
        .unwrap();
        assert_eq!(g.scale(-0.1, 0.0), 1.0);
        assert_eq!(g.scale(0.2, 0.0), 0.5);
        assert_eq!(g.scale(0.7, 0.0), 2.0);
        assert_eq!(NoGround.scale(0.7, 0.0), 1.0);
        let e = Ground::new(vec![FrictionPatch {
            min: [1.0, 0.0],
            max: [0.0, 1.0],
            mu_scale: 1.0,
        }])
        .unwrap_err();
        assert!(e.to_string().contains("friction_patches[0]"), "{e}");
        let e = Ground::new(vec![FrictionPatch {
            min: [0.0, 0.0],
            max: [1.0, 1.0],
            mu_scale: -1.0,
        }])
        .unwrap_err();
        assert!(e.to_string().contains("mu_scale"), "{e}");
    }
}
