"""The environment cards (``envs/<preset>/card.md``, compiled into the core) stay
true to their environments: the observation table lists the observation entries
in order, the action section states the action space and documents every entry,
the reward table lists the reward terms with the scene's weights, the stated
episode length and control period are the scene's, and the argument table lists
the scene keywords. A card that drifts from its environment fails here."""

from __future__ import annotations

import inspect
import re
import tomllib
from pathlib import Path

import gymnasium as gym
import pytest

from softsnake._core import BatchEnv, env_card, scene_preset, scene_presets
from softsnake.envs import ENV_IDS, SoftSnakeVectorEnv, card
from softsnake.envs.base import SCENE_KEYWORDS, make_spaces

REPO = Path(__file__).resolve().parents[2]
PRESETS = sorted(scene_presets())
ID_OF = {preset: env_id for env_id, preset in ENV_IDS.items()}


def section(text: str, title: str) -> str:
    """The body of the card's section ``## title`` (up to the next ``## ``)."""
    m = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    assert m is not None, f"the card has no section {title!r}"
    return m.group(1).strip()


def table_rows(text: str) -> list[list[str]]:
    """The body rows of the Markdown tables in ``text`` (header and rule left
    out), each a list of its stripped cells (``\\|`` is a literal bar)."""
    rows: list[list[str]] = []
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if not line.startswith("|"):
            continue
        if re.fullmatch(r"\|[-:| ]+\|", line):
            continue
        if i + 1 < len(lines) and re.fullmatch(r"\|[-:| ]+\|", lines[i + 1]):
            continue  # a header row
        cells = re.split(r"(?<!\\)\|", line.strip())[1:-1]
        rows.append([c.strip().replace("\\|", "|") for c in cells])
    return rows


def code(cell: str) -> str:
    """The text of a cell that is one code span."""
    m = re.fullmatch(r"`([^`]*)`", cell)
    assert m is not None, f"expected a code span, got {cell!r}"
    return m.group(1)


def numbers_after(text: str, key: str) -> set[float]:
    """Every value stated as ``key = <number>`` in ``text``."""
    return {float(v) for v in re.findall(rf"`{re.escape(key)} = ([0-9.]+)`", text)}


def check_card(preset: str, text: str) -> None:
    """Raises ``AssertionError`` where ``text`` (the card of ``preset``) says
    something its environment does not do."""
    batch = BatchEnv(1, scene=scene_preset(preset))
    action_space, observation_space = make_spaces(batch)
    scene = tomllib.loads(batch.scene_toml)
    assert text.startswith(f"# {ID_OF[preset]}\n"), "the title is the registered id"
    facts = {row[0]: row[1] for row in table_rows(text.split("\n## ", 1)[0]) if len(row) == 2}
    assert facts["Action Space"] == f"`{action_space}`"
    assert facts["Observation Space"] == f"`{observation_space}`"
    assert facts["import"] == f'`gymnasium.make("{ID_OF[preset]}")`'

    actions = section(text, "Action Space")
    n_seg = batch.n_links - 1
    assert actions.startswith(f"`{action_space}`"), "the action section starts with the space"
    if batch.action_mode == "valves":
        assert str(action_space) == f"MultiBinary({2 * n_seg})"
        assert "`2 (N-1)`" in actions and f"`N = {batch.n_links}`" in actions
    else:
        assert str(action_space) == f"Box(-1.0, 1.0, ({2 * n_seg + 1},), float32)"
        assert "`2 (N-1) + 1`" in actions and f"`N = {batch.n_links}`" in actions
        gait = scene["gait_action"]
        assert f"`gait_action.frequency = {gait['frequency']}`" in actions
        assert numbers_after(actions, "gait_action.bias_max") == {gait["bias_max"]}
    rows = table_rows(actions)
    assert [int(r[0]) for r in rows] == list(range(batch.action_dim)), "one action row per entry, in order"
    if batch.action_mode == "valves":
        sides = [r[1].split(" chamber")[0] + " " + r[1].rsplit(" ", 1)[1] for r in rows]
        assert sides == [f"{side} {j}" for j in range(n_seg) for side in ("left", "right")]

    obs = section(text, "Observation Space")
    assert obs.startswith(f"`{observation_space}`")
    rows = table_rows(obs)
    assert [int(r[0]) for r in rows] == list(range(batch.obs_dim))
    assert [code(r[1]) for r in rows] == batch.obs_names, "the observation table lists obs_names in order"

    rewards = section(text, "Rewards")
    rows = table_rows(rewards)
    assert [code(r[0]) for r in rows] == BatchEnv.reward_terms(), "the reward table lists the terms in order"
    for row in rows:
        key, value = re.match(r"`(\w+) = ([0-9.]+)`", row[2]).groups()
        assert float(value) == scene["task"][key], f"{key} of the card is not the scene's"
    assert numbers_after(rewards, "dt") == {batch.control_period}
    assert f"`L = {batch.body_length:g}` m" in rewards

    end = section(text, "Episode End")
    assert numbers_after(end, "episode_steps") == {batch.episode_steps}
    assert numbers_after(end, "episode_seconds") == {scene["episode_seconds"]}
    assert numbers_after(end, "max_episode_steps") == {gym.spec(ID_OF[preset]).max_episode_steps}
    assert numbers_after(text, "control_period") == {batch.control_period}, "every stated control period"
    assert ("arena" in end) and (batch.arena_radius is None) == ("has none" in end)

    args = section(text, "Arguments")
    keywords = [row for row in table_rows(args) if len(row) == 4]
    assert [code(r[0]) for r in keywords] == list(SCENE_KEYWORDS), "the keyword table lists SCENE_KEYWORDS"
    for row in keywords:
        assert row[2] == (f"`{SCENE_KEYWORDS[code(row[0])].key}`" if SCENE_KEYWORDS[code(row[0])].key else "any")
    defaults = {row[0].strip("`"): row[1] for row in table_rows(args) if len(row) == 3}
    params = inspect.signature(SoftSnakeVectorEnv.__init__).parameters
    assert defaults["autoreset_mode"] == f"`{params['autoreset_mode'].default.name}`"
    assert defaults["max_episode_steps"] == f"`{params['max_episode_steps'].default}`"
    assert defaults["action_space_type"] == f'`"{params["action_space_type"].default}"`'
    assert "v0" in section(text, "Version History")


def test_every_registered_id_has_a_preset_and_a_card() -> None:
    assert sorted(ENV_IDS.values()) == PRESETS
    for env_id, preset in ENV_IDS.items():
        assert card(env_id) == card(preset) == env_card(preset)
    with pytest.raises(ValueError, match="SoftSnake-v0"):
        card("SoftSnakeSwim-v0")
    with pytest.raises(TypeError):
        card(3)  # type: ignore[arg-type]


@pytest.mark.parametrize("preset", PRESETS)
def test_the_card_is_true_to_its_environment(preset: str) -> None:
    check_card(preset, env_card(preset))
    path = REPO / "envs" / preset / "card.md"
    if path.is_file():  # the repository's copy too, before the extension is rebuilt
        check_card(preset, path.read_text())


@pytest.mark.parametrize("preset", PRESETS)
def test_the_shipped_card_is_the_repository_file(preset: str) -> None:
    path = REPO / "envs" / preset / "card.md"
    if not path.is_file():
        pytest.skip("not run from the repository")
    assert env_card(preset) == path.read_text(), "rebuild the extension after editing the card"


def swap_lines(text: str, a: str, b: str) -> str:
    lines = text.splitlines(keepends=True)
    i = next(k for k, line in enumerate(lines) if a in line)
    j = next(k for k, line in enumerate(lines) if b in line)
    lines[i], lines[j] = lines[j], lines[i]
    return "".join(lines)


@pytest.mark.parametrize(
    "mutate",
    [
        lambda t: swap_lines(t, "| `v_forward` |", "| `v_lateral` |"),
        lambda t: t.replace("| `heading` |", "| `heading_error` |"),
        lambda t: t.replace("`episode_steps = 600`", "`episode_steps = 601`"),
        lambda t: t.replace("`control_period = 0.05`", "`control_period = 0.1`", 1),
        lambda t: swap_lines(t, "| 0 | left chamber valve of segment 0 |", "| 1 | right chamber valve of segment 0 |"),
        lambda t: t.replace("`switch_weight = 0.002`", "`switch_weight = 0.02`"),
        lambda t: t.replace("`max_episode_steps = 600`", "`max_episode_steps = 500`"),
        lambda t: t.replace("| `autoreset_mode` | `NEXT_STEP` |", "| `autoreset_mode` | `SAME_STEP` |"),
    ],
    ids=["swapped-obs-rows", "renamed-term", "episode-steps", "control-period", "swapped-valves", "weight",
         "max-episode-steps", "autoreset-default"],
)
def test_a_broken_card_fails_the_check(mutate) -> None:
    text = env_card("straight")
    broken = mutate(text)
    assert broken != text
    with pytest.raises((AssertionError, KeyError)):
        check_card("straight", broken)
