"""The one table of scene keywords (``softsnake.envs.base.SCENE_KEYWORDS``): every
front takes the same keywords, rejects the same unknown ones, and documents each
from the table."""

from __future__ import annotations

import pytest

from softsnake.envs import SoftSnakeEnv, SoftSnakeVectorEnv
from softsnake.envs.base import SCENE_KEYWORDS, scene_overrides
from softsnake.sb3 import SoftSnakeVecEnv


def _fronts() -> list[type]:
    return [SoftSnakeEnv, SoftSnakeVectorEnv, SoftSnakeVecEnv]


@pytest.mark.parametrize("cls", _fronts(), ids=lambda c: c.__name__)
def test_unknown_keyword_is_named_with_the_allowed_ones(cls):
    with pytest.raises(TypeError, match=rf"{cls.__name__} got an unexpected keyword argument 'colour'; ") as e:
        cls(colour=3)
    with pytest.raises(TypeError, match=r"got unexpected keyword arguments 'colour', 'size'; "):
        cls(colour=3, size=1)
    for name in SCENE_KEYWORDS:
        if name != "task":  # an explicit parameter of every front
            assert repr(name) in str(e.value)


@pytest.mark.parametrize("cls", _fronts(), ids=lambda c: c.__name__)
def test_docstrings_carry_the_table(cls):
    for name, kw in SCENE_KEYWORDS.items():
        assert f"``{name}``" in cls.__doc__ and kw.doc in cls.__doc__, name


def test_each_keyword_sets_its_scene_key():
    values = {
        "task": "goal",
        "randomize": False,
        "action_mode": "gait",
        "goal_distance": 2.0,
        "actuator": "compliant",
    }
    for name, kw in SCENE_KEYWORDS.items():
        if kw.key is None:
            continue
        got = scene_overrides(**{name: values.get(name, 0.5)})
        assert list(got) == [kw.key], name
    assert scene_overrides(overrides={"arena.radius": 1.0}, goal_radius=0.3) == {
        "task.goal_radius": 0.3,
        "arena.radius": 1.0,
    }
    with pytest.raises(TypeError, match="colour"):
        scene_overrides(colour=1)
