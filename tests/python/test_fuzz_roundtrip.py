"""Lossless round trips from Python, bit for bit for every float: random models
through pickle, JSON, TOML, ``to_dict`` and ``copy.deepcopy``; random scenes
through the environments' TOML and their pickling. (The core's own TOML/JSON
property over models and scenes: ``tests/roundtrip.rs``.)"""

from __future__ import annotations

import copy
import pickle
from typing import Any

import numpy as np
import pytest
from fuzzing import FUZZ
from hypothesis import given
from hypothesis import strategies as st

import softsnake as ss
import softsnake._core as core
from softsnake.envs import SoftSnakeEnv

tomllib = pytest.importorskip("tomllib")


def floats(lo: float, hi: float) -> st.SearchStrategy[float]:
    # every mantissa bit in use: the values a fit or a randomiser produces
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


#: Valid, physically sensible ranges of every float field of a model.
RANGES = {
    "l1": (0.0, 0.05),
    "l2": (0.005, 0.1),
    "mass": (1e-3, 1.0),
    "inertia": (1e-9, 1e-2),
    "gravity": (0.0, 20.0),
    "mu_t": (0.0, 2.0),
    "mu_n": (0.0, 2.0),
    "friction_eps": (1e-5, 0.1),
    "bending_stiffness": (1e-4, 1e-2),
    "tau1": (0.02, 5.0),
    "tau2": (0.02, 5.0),
    "kappa_max": (1.0, 60.0),
    "p_sat": (0.5, 10.0),
    "p_max": (4.0, 100.0),
    "tail_drag": (0.0, 1.0),
}
#: Per-segment (N-1 values) and per-link (N values) lists.
SEGMENT_RANGES = {
    "segment_gain": (0.1, 3.0),
    "segment_offset": (-5.0, 5.0),
    "segment_tau1_scale": (0.2, 5.0),
    "segment_tau2_scale": (0.2, 5.0),
    "segment_asymmetry": (-0.9, 0.9),
    "segment_stiffness_scale": (0.1, 10.0),
}


@st.composite
def models(draw) -> ss.SnakeModel:
    n = draw(st.integers(2, 12))
    kw: dict[str, Any] = {"n_links": n, "friction": draw(st.sampled_from(["tanh", "coulomb"])),
                          "actuator": draw(st.sampled_from(["kinematic", "compliant"]))}
    for name, (lo, hi) in RANGES.items():
        if draw(st.booleans()):
            kw[name] = draw(floats(lo, hi))
    for name, (lo, hi) in SEGMENT_RANGES.items():
        if draw(st.booleans()):
            kw[name] = draw(st.lists(floats(lo, hi), min_size=n - 1, max_size=n - 1))
    if draw(st.booleans()):
        kw["link_friction_scale"] = draw(st.lists(floats(0.0, 3.0), min_size=n, max_size=n))
    return ss.SnakeModel(**kw)


def bits(v: Any) -> Any:
    """A field value with every float as its exact hex form."""
    if isinstance(v, float):
        return v.hex()
    if isinstance(v, (list, tuple)):
        return [bits(x) for x in v]
    return v


def same_bits(a: ss.SnakeModel, b: ss.SnakeModel) -> None:
    assert a == b
    da, db = a.to_dict(), b.to_dict()
    assert {k: bits(v) for k, v in da.items()} == {k: bits(v) for k, v in db.items()}


@FUZZ
@given(m=models())
def test_models_round_trip_bit_for_bit(m):
    same_bits(pickle.loads(pickle.dumps(m)), m)
    same_bits(ss.SnakeModel.from_json(m.to_json()), m)
    same_bits(ss.SnakeModel.from_toml(m.to_toml()), m)
    same_bits(ss.SnakeModel(**m.to_dict()), m)
    same_bits(copy.deepcopy(m), m)
    same_bits(m.replace(), m)


#: Scene keys with valid float ranges (dotted, as `overrides` takes them).
SCENE_FLOATS = {
    "episode_seconds": (1.0, 100.0),
    "pressure": (0.0, 10.0),
    "clock_frequency": (0.0, 10.0),
    "task.progress_weight": (-1e6, 1e6),
    "task.lateral_weight": (-1e6, 1e6),
    "task.heading_weight": (-10.0, 10.0),
    "task.switch_weight": (0.0, 1.0),
    "task.goal_bonus": (0.0, 100.0),
    "task.goal_angle": (0.0, 3.14),
    "task.goal_radius": (0.01, 2.0),
    "task.target_heading_range": (0.0, 3.14),
    "randomize.gain": (0.0, 0.9),
    "randomize.offset_segment": (0.0, 5.0),
    "randomize.tau": (0.0, 0.9),
    "randomize.asymmetry": (0.0, 0.9),
    "randomize.tail_drag": (0.0, 10.0),
    "randomize.friction_spread": (0.0, 0.9),
    "sensor_noise.kappa": (0.0, 5.0),
    "sensor_noise.velocity": (0.0, 1.0),
    "arena.radius": (0.1, 100.0),
    "gait_action.bias_max": (0.0, 1.0),
}


def lookup(table: dict, key: str) -> Any:
    for part in key.split("."):
        table = table[part]
    return table


@st.composite
def scene_overrides(draw) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, (lo, hi) in SCENE_FLOATS.items():
        if draw(st.booleans()):
            out[key] = draw(floats(lo, hi))
    period = draw(floats(0.01, 0.1))
    out["control_period"] = period
    out["physics_dt"] = draw(floats(period / 4, period))
    lo = draw(floats(0.5, 5.0))
    out["task.goal_distance"] = [lo, draw(floats(lo, 20.0))]
    return out


@FUZZ
@given(overrides=scene_overrides(), scene=st.sampled_from(core.scene_presets()))
def test_scenes_round_trip_bit_for_bit_through_the_environments(overrides, scene):
    b = core.BatchEnv(1, seed=0, scene=core.scene_preset(scene), overrides=overrides)
    text = b.scene_toml
    parsed = tomllib.loads(text)
    for key, value in overrides.items():
        assert bits(lookup(parsed, key)) == bits(value), key
    again = core.BatchEnv(1, seed=0, scene=text)
    assert again.scene_toml == text
    np.testing.assert_array_equal(again.reset(seed=3), core.BatchEnv(1, seed=0, scene=text).reset(seed=3))
    b.close()
    again.close()


@FUZZ
@given(overrides=scene_overrides())
def test_pickled_environments_keep_their_scene_bit_for_bit(overrides):
    env = SoftSnakeEnv(overrides=overrides)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.batch.scene_toml == env.batch.scene_toml
    a, _ = env.reset(seed=5)
    b, _ = clone.reset(seed=5)
    assert a.tobytes() == b.tobytes()
    action = np.ones(env.action_space.shape, np.uint8)
    assert env.step(action)[0].tobytes() == clone.step(action)[0].tobytes()
    env.close()
    clone.close()
