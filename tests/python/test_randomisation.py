"""Domain randomisation and sensor noise, held statistically to what the documents
say, at fixed seeds.

The ranges have one home, the scene's ``[randomize]`` table (its defaults in the core);
each environment card's randomisation table and the table of ``docs/model.md`` (section
9.5, the defaults) are checked against it here, and the drawn snakes are tested against
the card's text. Every randomised quantity stays inside its stated range, reaches
within 1 % of both ends, and passes a Kolmogorov-Smirnov test against its stated
distribution; the sensor noise of each observation group has its configured standard
deviation (a chi-square test on noisy minus noise-free observations of the same
snakes), zero mean and a normal shape.

Confidence: a correct implementation at a random seed fails a test's statistical
checks together with probability at most 1e-6 (each of its K checks at 1e-6 / K). The
seeds are fixed, so a pass is reproducible."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from softsnake._core import BatchEnv, SnakeModel, env_card, scene_preset, scene_presets
from softsnake.envs import SoftSnakeVectorEnv

REPO = Path(__file__).resolve().parents[2]
ALPHA = 1e-6  # the probability that a test's statistical checks fail a correct implementation

NUM = r"([0-9]+(?:\.[0-9]+)?)"
# each row of a card's randomisation table: its quantity and what its text states, as
# the scene's [randomize] keys
CARD_ROWS = {
    "segment gain": [("gain", rf"^`1 \+- {NUM}`, per segment$")],
    "curvature offset shared by all segments": [
        ("offset_common", rf"^magnitude uniform in `\[{NUM}, {NUM}\]` 1/m, random sign \(")
    ],
    "extra curvature offset": [("offset_segment", rf"^`\+- {NUM}` 1/m, per segment$")],
    "chamber and curvature time constants": [("tau", rf"^scales `1 \+- {NUM}`, per segment$")],
    "left/right asymmetry": [("asymmetry", rf"^`\+- {NUM}`, per segment$")],
    "tubing drag at the tail": [("tail_drag", rf"^uniform in `\[0, {NUM}\]` times `m g`, N$")],
    "ground friction": [("friction_spread", rf"^scale `1 \+- {NUM}`, per link$")],
    "bending stiffness scale (compliant actuator only)": [("stiffness", rf"^`1 \+- {NUM}`, per segment$")],
}
# the same of docs/model.md's table (quantity, default draw, applied)
DOC_ROWS = {
    "segment gain `g_j`": [("gain", rf"^1 \+- {NUM}, per segment$")],
    "curvature offset `b_j`": [
        ("offset_common", rf"^a shared magnitude in \[{NUM}, {NUM}\] 1/m with a random sign"),
        ("offset_segment", rf"plus \+-{NUM} 1/m per segment$"),
    ],
    "scales of `tau1`, `tau2`": [("tau", rf"^1 \+- {NUM}, per segment, each independently$")],
    "left/right asymmetry `a_j`": [("asymmetry", rf"^\+-{NUM}, per segment$")],
    "tail drag `D`": [("tail_drag", rf"^\[0, {NUM}\] m g$")],
    "friction scale `k_i`": [("friction_spread", rf"^1 \+- {NUM}, per link$")],
    "bending stiffness scale (compliant actuator only)": [("stiffness", rf"^1 \+- {NUM}, per segment$")],
}


def table_ranges(text: str, rows: dict[str, list[tuple[str, str]]]) -> dict[str, float | list[float]]:
    """The ranges that the Markdown table of ``text`` states (first two cells of each
    row named in ``rows``), as the scene's ``[randomize]`` keys; every row of ``rows``
    must be there."""
    got: dict[str, float | list[float]] = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) < 2 or cells[0] not in rows:
            continue
        for key, pattern in rows[cells[0]]:
            m = re.search(pattern, cells[1])
            assert m is not None, f"the row {cells[0]!r} does not state {key} as expected: {cells[1]!r}"
            values = [float(v) for v in m.groups()]
            got[key] = values if len(values) > 1 else values[0]
    missing = {k for specs in rows.values() for k, _ in specs} - set(got)
    assert not missing, f"the table states no {sorted(missing)}"
    return got


def randomize_of(scene_text: str) -> dict[str, float | list[float]]:
    """The effective ``[randomize]`` table of a scene, without ``enabled``."""
    table = tomllib.loads(BatchEnv(1, scene=scene_text).scene_toml)["randomize"]
    table.pop("enabled")
    return table


def section_95() -> str:
    text = (REPO / "docs" / "model.md").read_text()
    m = re.search(r"^### 9\.5 Domain randomisation\n(.*?)(?=^#)", text, re.S | re.M)
    assert m is not None
    return m.group(1)


@pytest.mark.parametrize("preset", sorted(scene_presets()))
def test_each_card_states_its_scenes_ranges(preset):
    assert table_ranges(env_card(preset), CARD_ROWS) == randomize_of(scene_preset(preset))


def test_the_models_documentation_states_the_default_ranges():
    assert table_ranges(section_95(), DOC_ROWS) == randomize_of("episode_seconds = 30.0")


@pytest.mark.parametrize(
    ("old", "new"),
    [("`1 +- 0.15`, per segment", "`1 +- 0.16`, per segment"), ("`[0.4, 1.6]`", "`[0.4, 1.5]`"),
     ("`[0, 0.3]`", "`[0, 0.2]`"), ("scale `1 +- 0.1`", "scale `1 +- 0.2`")],
)
def test_a_card_with_a_wrong_range_fails(old, new):
    text = env_card("straight")
    assert old in text
    with pytest.raises(AssertionError):
        assert table_ranges(text.replace(old, new), CARD_ROWS) == randomize_of(scene_preset("straight"))


# ---- the drawn snakes ----------------------------------------------------------------------------

SNAKES = 2000


def drawn_snakes(preset: str, n: int) -> list[dict]:
    """The models of ``n`` episodes (seeds 0 .. n-1) of ``preset``, as dicts."""
    batch = BatchEnv(1, scene=scene_preset(preset), num_threads=1)
    out = []
    for seed in range(n):
        batch.reset_one(0, seed=seed)
        out.append(SnakeModel.from_toml(batch.env_model_toml(0)).to_dict())
    batch.close()
    return out


class Checks:
    """Collects a test's statistical checks, each at ``ALPHA / count``."""

    def __init__(self, count: int) -> None:
        self.level, self.count, self.done = ALPHA / count, count, 0

    def p(self, name: str, p: float) -> None:
        self.done += 1
        assert p > self.level, f"{name}: p = {p:.3g} below {self.level:.3g}"

    def uniform(self, name: str, x: np.ndarray, lo: float, hi: float) -> None:
        """Inside [lo, hi], within 1 % of the width of both ends (a false failure has
        probability 2 * 0.99^n, under 1e-8 for the sizes here), and uniform (KS)."""
        assert x.min() >= lo and x.max() <= hi, f"{name}: drawn in [{x.min()}, {x.max()}], stated [{lo}, {hi}]"
        assert x.min() < lo + 0.01 * (hi - lo) and x.max() > hi - 0.01 * (hi - lo), (
            f"{name}: drawn in [{x.min()}, {x.max()}], narrower than the stated [{lo}, {hi}]"
        )
        self.p(name, stats.kstest(x, stats.uniform(loc=lo, scale=hi - lo).cdf).pvalue)


def test_every_randomised_quantity_is_drawn_from_its_cards_range_and_distribution():
    stated = table_ranges(env_card("straight"), CARD_ROWS)
    snakes = drawn_snakes("straight", SNAKES)
    seg = {k: np.array([s[f"segment_{k}"] for s in snakes]) for k in ("gain", "offset", "tau1_scale", "tau2_scale",
                                                                     "asymmetry")}
    checks = Checks(count=10)
    w = stated["gain"]
    checks.uniform("segment gain", seg["gain"].ravel(), 1 - w, 1 + w)
    w = stated["tau"]
    checks.uniform("tau1 scale", seg["tau1_scale"].ravel(), 1 - w, 1 + w)
    checks.uniform("tau2 scale", seg["tau2_scale"].ravel(), 1 - w, 1 + w)
    w = stated["asymmetry"]
    checks.uniform("asymmetry", seg["asymmetry"].ravel(), -w, w)
    w = stated["friction_spread"]
    checks.uniform("link friction scale", np.array([s["link_friction_scale"] for s in snakes]).ravel(), 1 - w, 1 + w)
    weight = np.array([s["mass"] * s["gravity"] for s in snakes])
    checks.uniform("tail drag / (m g)", np.array([s["tail_drag"] for s in snakes]) / weight, 0.0, stated["tail_drag"])

    # the offsets b_j = s M + u_j (nominal offsets 0): the sign s of the shared part is
    # the sign of the mean (|mean u| <= w <= the smallest M), fair; differences of two
    # segments are the per-segment parts' (triangular on [-2w, 2w]); s times the mean is
    # M + mean u, against a sample of the stated distributions
    b = seg["offset"]
    lo, hi = stated["offset_common"]
    w = stated["offset_segment"]
    assert w <= lo, "the sign of the shared offset is then the sign of the mean"
    sign = np.sign(b.mean(axis=1))
    checks.p("sign of the shared offset", stats.binomtest(int(np.sum(sign > 0)), SNAKES).pvalue)
    diffs = np.concatenate([b[:, 0] - b[:, 1], b[:, 2] - b[:, 3]])
    assert np.abs(diffs).max() <= 2 * w and np.abs(diffs).max() > 0.9 * 2 * w
    triangular = stats.triang(0.5, loc=-2 * w, scale=4 * w)
    checks.p("per-segment offset (differences)", stats.kstest(diffs, triangular.cdf).pvalue)
    shared = sign * b.mean(axis=1)
    assert shared.min() >= lo - w and shared.max() <= hi + w
    rng = np.random.default_rng(12345)
    ref = rng.uniform(lo, hi, 400_000) + rng.uniform(-w, w, (400_000, b.shape[1])).mean(axis=1)
    checks.p("shared offset magnitude", stats.ks_2samp(shared, ref).pvalue)
    # independent draws per segment: two segments' gains are uncorrelated
    checks.p("gains of two segments uncorrelated", stats.pearsonr(seg["gain"][:, 0], seg["gain"][:, 1]).pvalue)
    assert checks.done == checks.count


# ---- sensor noise --------------------------------------------------------------------------------

# a standard deviation per noise key, each different so that a swap is seen
NOISE = {"kappa": 0.5, "kappa_dot": 3.0, "velocity": 0.02, "heading_rate": 0.3, "heading": 0.1, "position": 0.05}
# the noise key of each observation group (None: no noise)
GROUP_NOISE = {"kappa": "kappa", "kappa_dot": "kappa_dot", "velocity": "velocity", "heading_rate": "heading_rate",
               "heading_error": "heading", "lateral_offset": "position", "goal_distance": "position",
               "valves": None, "clock": None}


def noise_samples(envs: int = 32, steps: int = 150) -> dict[str, np.ndarray]:
    """Noisy minus noise-free observations of the same snakes (same seeds and actions;
    the noise draws come after the snake's and the goal's), per observation group; the
    heading error's as the difference of the angles its sin and cos encode. The goal
    task: every group is computed (no goal is reached in 7.5 s)."""
    rng = np.random.default_rng(7)
    actions = rng.integers(0, 2, (steps, envs, 8)).astype(np.uint8)
    overrides = {f"sensor_noise.{k}": v for k, v in NOISE.items()}
    runs = []
    for noisy in (False, True):
        env = SoftSnakeVectorEnv(envs, scene="goal", overrides=overrides if noisy else None)
        obs, _ = env.reset(seed=11)
        rows = [obs]
        for a in actions:
            obs, _, term, trunc, _ = env.step(a)
            assert not (term.any() or trunc.any())
            rows.append(obs)
        runs.append((np.array(rows, dtype=np.float64), env.unwrapped.observation_structure))
        env.close()
    (clean, slices), (noisy, _) = runs
    out = {}
    for group, sl in slices.items():
        a, b = clean[..., sl], noisy[..., sl]
        if group == "heading_error":
            d = np.arctan2(b[..., 0], b[..., 1]) - np.arctan2(a[..., 0], a[..., 1])
            out[group] = (d + np.pi) % (2 * np.pi) - np.pi
        else:
            out[group] = (b - a).ravel()
    return out


def test_sensor_noise_has_its_configured_size_in_every_group():
    samples = noise_samples()
    assert set(samples) == set(GROUP_NOISE)
    noisy_groups = [g for g, k in GROUP_NOISE.items() if k is not None]
    checks = Checks(count=3 * len(noisy_groups))
    for group, key in GROUP_NOISE.items():
        d = samples[group].ravel()
        if key is None:
            assert np.all(d == 0.0), f"{group} is noisy"
            continue
        sd, n = NOISE[key], d.size
        assert n >= 4800
        # chi-square: sum (d / sd)^2 ~ chi2(n) (zero mean); two-sided
        q = float(np.sum((d / sd) ** 2))
        cdf = stats.chi2.cdf(q, n)
        checks.p(f"{group}: sd {sd * np.sqrt(q / n):.4g} against {sd}", 2 * min(cdf, 1 - cdf))
        checks.p(f"{group}: mean {d.mean():.3g}", 2 * stats.norm.sf(abs(d.mean()) / (sd / np.sqrt(n))))
        checks.p(f"{group}: normal", stats.kstest(d / sd, "norm").pvalue)
    assert checks.done == checks.count
