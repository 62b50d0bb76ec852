//! The registered environments' scenes, compiled in from the repository's
//! top-level `envs/` folder (`envs/<name>/scene.toml`), which is their one copy:
//! the Python package and every other client read them from here. Each scene
//! comes with its environment's card (`envs/<name>/card.md`): the page that
//! documents the environment (actions, observations, rewards, episodes).

use crate::env::scene::Scene;
use crate::error::{Result, SnakeError};

/// A scene preset: its name and its TOML text.
#[derive(Debug, Clone, Copy)]
pub struct ScenePreset {
    /// The name (`scene = "<name>"` in Python).
    pub name: &'static str,
    /// The scene file.
    pub toml: &'static str,
    /// The environment's card (Markdown).
    pub card: &'static str,
}

/// Every scene preset.
pub const SCENE_PRESETS: [ScenePreset; 4] = [
    ScenePreset {
        name: "straight",
        toml: include_str!("../../envs/straight/scene.toml"),
        card: include_str!("../../envs/straight/card.md"),
    },
    ScenePreset {
        name: "goal",
        toml: include_str!("../../envs/goal/scene.toml"),
        card: include_str!("../../envs/goal/card.md"),
    },
    ScenePreset {
        name: "speed",
        toml: include_str!("../../envs/speed/scene.toml"),
        card: include_str!("../../envs/speed/card.md"),
    },
    ScenePreset {
        name: "straight_gait",
        toml: include_str!("../../envs/straight_gait/scene.toml"),
        card: include_str!("../../envs/straight_gait/card.md"),
    },
];

/// The names of the scene presets.
pub fn scene_preset_names() -> Vec<&'static str> {
    SCENE_PRESETS.iter().map(|p| p.name).collect()
}

/// The scene preset called `name` (the error lists the presets).
pub fn scene_preset(name: &str) -> Result<&'static ScenePreset> {
    SCENE_PRESETS
        .iter()
        .find(|p| p.name == name)
        .ok_or_else(|| SnakeError::invalid("scene", name, format!("a preset among {:?}", scene_preset_names())))
}

impl Scene {
    /// The scene of preset `name`.
    pub fn preset(name: &str) -> Result<Scene> {
        Scene::from_toml(scene_preset(name)?.toml)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_parses_and_validates() {
        for p in SCENE_PRESETS {
            Scene::preset(p.name).unwrap().validate().unwrap();
        }
        assert!(scene_preset("swim").unwrap_err().to_string().contains("straight_gait"));
    }

    #[test]
    fn every_preset_has_a_card_with_a_title() {
        for p in SCENE_PRESETS {
            assert!(p.card.starts_with("# "), "{}", p.name);
            assert!(p.card.contains(&format!("`{}`", p.name)), "{}", p.name);
        }
    }
}
