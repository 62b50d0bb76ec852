"""A missing optional extra is an error that names the extra to install (each
module simulated missing with ``sys.modules[name] = None``), a missing test
dependency fails the test session (``conftest.py``), and the progress bars with and
without tqdm."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import pytest

from softsnake import sweep
from softsnake.extras import MissingExtraError, require
from softsnake.progress import progress

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:  # `pytest` alone does not put the repository root on the path
    sys.path.insert(0, str(REPO))


def _missing(monkeypatch, *modules: str) -> None:
    for name in modules:
        monkeypatch.setitem(sys.modules, name, None)


def test_a_missing_test_dependency_fails_the_session_naming_it_and_the_install_command(monkeypatch):
    import conftest  # tests/python/conftest.py, the session's check

    reqs = conftest.extra_requirements()
    assert {"pytest", "scipy", "stable-baselines3", "tianshou", "pygame"} <= {r.name for r in reqs}
    assert conftest.missing(reqs) == []  # this session started, so nothing is missing
    real = conftest.version

    def without_tianshou(name: str) -> str:
        if name == "tianshou":
            raise conftest.PackageNotFoundError(name)
        return "1.0" if name == "scipy" else real(name)

    monkeypatch.setattr(conftest, "version", without_tianshou)
    with pytest.raises(pytest.UsageError) as e:
        conftest.pytest_configure(None)
    msg = str(e.value)
    assert "tianshou is not installed (required: tianshou>=" in msg
    assert "scipy 1.0 is installed, the test extra requires scipy>=" in msg
    assert 'python -m pip install -e ".[test]"' in msg
    assert "pytest is" not in msg


def test_require_names_the_extra_and_checks_it(monkeypatch):
    _missing(monkeypatch, "cma")
    with pytest.raises(MissingExtraError, match=r"softsnake.tools.fit needs cma.*pip install '\.\[tools\]'") as e:
        require("cma", "tools", "softsnake.tools.fit")
    assert isinstance(e.value, ModuleNotFoundError) and e.value.name == "cma"
    with pytest.raises(ValueError, match="extra must be one of"):
        require("numpy", "everything", "x")
    assert require("numpy", "rl", "x").__name__ == "numpy"


def test_the_fit_without_cma_names_the_tools_extra(monkeypatch):
    from softsnake.tools.fit import fit_model

    _missing(monkeypatch, "cma")
    with pytest.raises(MissingExtraError, match=r"'\.\[tools\]'"):
        fit_model(None, None, None)  # refused before it reads anything


def test_the_fit_command_without_cma_is_one_line(monkeypatch, tmp_path, capsys):
    from softsnake import SnakeModel
    from softsnake.tools import cli
    from softsnake.tools.recording import write_recording, write_schedule
    from softsnake.tools.synthetic import identification_schedule, synthesize

    sched = identification_schedule(5, duration=2.0, blocks=((0.5, 0.6, 1.0),))
    write_recording(tmp_path / "rec.csv", synthesize(SnakeModel.paper_robot(), sched, duration=2.0, dt=1e-2))
    write_schedule(tmp_path / "sched.csv", sched)
    _missing(monkeypatch, "cma")
    argv = [str(tmp_path / "rec.csv"), "--valves", str(tmp_path / "sched.csv"), "--out", str(tmp_path / "m.toml")]
    assert cli.fit_main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pip install '.[tools]'" in err and "Traceback" not in err


def test_the_sb3_vecenv_without_stable_baselines3_names_the_rl_extra(monkeypatch):
    _missing(monkeypatch, "stable_baselines3", "stable_baselines3.common.vec_env.base_vec_env")
    monkeypatch.delitem(sys.modules, "softsnake.sb3", raising=False)
    with pytest.raises(MissingExtraError, match=r"softsnake.sb3 needs stable-baselines3.*'\.\[rl\]'"):
        importlib.import_module("softsnake.sb3")


def test_training_without_pyyaml_names_the_rl_extra(monkeypatch):
    _missing(monkeypatch, "yaml")
    monkeypatch.delitem(sys.modules, "training.config", raising=False)
    with pytest.raises(MissingExtraError, match=r"training needs pyyaml.*'\.\[rl\]'"):
        importlib.import_module("training.config")


def test_ray_features_without_ray_name_the_ray_extra(monkeypatch):
    _missing(monkeypatch, "ray")
    pts = sweep.grid({"frequency": [0.5], "pressure": [3.75]})
    with pytest.raises(MissingExtraError, match=r"'\.\[ray\]'"):
        sweep.sweep(pts, settings=sweep.Settings(duration=2.0, transient=1.0), use_ray=True)


def test_human_rendering_without_pygame_names_the_human_extra(monkeypatch):
    from softsnake.envs import SoftSnakeEnv

    _missing(monkeypatch, "pygame")
    with pytest.raises(MissingExtraError, match=r"render_mode=\"human\" needs pygame.*'\.\[human\]'"):
        SoftSnakeEnv(render_mode="human")


def test_figures_without_matplotlib_name_the_plot_extra(monkeypatch, tmp_path):
    _missing(monkeypatch, "matplotlib", "matplotlib.pyplot")
    pts = [{"frequency": f, "pressure": p} for f in (0.4, 0.6) for p in (3.5, 4.0)]
    with pytest.raises(MissingExtraError, match=r"'\.\[plot\]'"):
        sweep.plot_contour(tmp_path / "s.png", pts, sweep.np.zeros((4, len(sweep.METRICS))))


def test_progress_without_tqdm_counts_on_stderr(monkeypatch, capsys):
    _missing(monkeypatch, "tqdm")
    assert list(progress(range(3), desc="rollouts", unit="chunks")) == [0, 1, 2]
    assert capsys.readouterr().err.strip().splitlines()[-1].startswith("rollouts: 3/3 chunks (100 %)")
    with progress(total=5, desc="fit", enabled=False) as bar:
        bar.update(5)
    assert list(progress([4, 5], enabled=False)) == [4, 5]
    assert capsys.readouterr().err == ""


def test_progress_uses_tqdm_when_installed(capsys):
    import tqdm
    bar = progress(range(2), desc="x")
    assert isinstance(bar, tqdm.tqdm)
    assert list(bar) == [0, 1]


def test_a_sweep_shows_its_chunks(capsys):
    pts = sweep.grid({"frequency": [0.4, 0.6], "pressure": [3.5, 4.0]})
    settings = sweep.Settings(duration=2.0, transient=1.0)
    quiet = sweep.sweep(pts, settings=settings, chunk_size=2)
    assert capsys.readouterr().err == ""
    shown = sweep.sweep(pts, settings=settings, chunk_size=2, show_progress=True)
    err = capsys.readouterr().err
    assert "sweep of 4 points" in err and "2/2" in err
    assert (quiet == shown).all()
