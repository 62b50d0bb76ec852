"""The main job's PPO training on an idle and on a busy machine, with the core's
threads set each way, in one run.

    python benchmarks/busy_training.py [--timesteps 160000] [--out benchmarks/busy_training.md]

Trains `training/configs/straight_short.yaml` (the main job's config: 32 snakes,
torch on one thread) for `--timesteps` steps with the environment on one thread,
on two threads of rayon's pool, and on two threads with spinning helpers (the
config's setting), first with no other load of this script's, then beside two
CPU-bound processes (pure-Python loops, as many as this machine has cores when it
has two). Each cell is one training run; the table gives its wall time, the
environment's share of it, and the ratio to the fastest setting under the same
load. The machine's own load average is printed with each condition: the
machine is shared, and a run is only comparable with its neighbours in the table.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from report import publish

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "training" / "configs" / "straight_short.yaml"
SETTINGS = [
    ("1 thread", 1, False),
    ("2 threads (rayon)", 2, False),
    ("2 threads, spin_wait (the config)", 2, True),
]


def _burn() -> None:
    x = 0
    while True:
        x = (x * 1103515245 + 12345) % 2147483648


def _config(tmp: Path, threads: int, spin: bool) -> Path:
    text = CONFIG.read_text()
    text = text.replace("env_threads: 2", f"env_threads: {threads}")
    text = text.replace("env_spin_wait: true", f"env_spin_wait: {'true' if spin else 'false'}")
    assert f"env_threads: {threads}" in text and f"env_spin_wait: {'true' if spin else 'false'}" in text
    path = tmp / f"cfg_{threads}_{int(spin)}.yaml"
    path.write_text(text)
    return path


def _train(cfg: Path, out: Path, timesteps: int) -> dict:
    cmd = [sys.executable, "-m", "training.train", "--config", str(cfg), "--out", str(out)]
    cmd += ["--timesteps", str(timesteps), "--no-progress-bar"]
    subprocess.run(cmd, cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    return json.loads((out / "run.json").read_text())


def main() -> int:
    p = argparse.ArgumentParser(
        prog="python benchmarks/busy_training.py",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--timesteps", type=int, default=160_000, help="environment steps per run (default: 160000)")
    p.add_argument("--hogs", type=int, default=2, help="CPU-bound processes of the busy condition (default: 2)")
    p.add_argument("--out", type=Path, default=None, help="write the table (Markdown) here (default: print only)")
    args = p.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        for hogs in (0, args.hogs):
            procs = [mp.Process(target=_burn, daemon=True) for _ in range(hogs)]
            for pr in procs:
                pr.start()
            try:
                time.sleep(1.0 if hogs else 0.0)
                load_before = os.getloadavg()[0]
                cells = []
                for name, threads, spin in SETTINGS:
                    run = _train(_config(tmp, threads, spin), tmp / f"run_{hogs}_{threads}_{int(spin)}", args.timesteps)
                    cells.append((name, run["wall_time_s"], run["env_time_fraction"]))
                    print(f"hogs {hogs}, {name}: {run['wall_time_s']:.1f} s", file=sys.stderr, flush=True)
                load_after = os.getloadavg()[0]
            finally:
                for pr in procs:
                    pr.terminate()
                    pr.join()
            best = min(c[1] for c in cells)
            for name, wall, frac in cells:
                rows.append((hogs, load_before, load_after, name, wall, frac, wall / best))
    lines = [
        f"{os.cpu_count()} cores; `{CONFIG.relative_to(ROOT)}` for {args.timesteps:,} steps per run"
        " (torch on one thread); one run per cell.",
        "",
        "| other CPU-bound processes | load average (before, after) | core threads | wall time (s)"
        " | environment share | x fastest |",
        "| ---: | --- | --- | ---: | ---: | ---: |",
    ]
    for hogs, lb, la, name, wall, frac, ratio in rows:
        lines.append(f"| {hogs} | {lb:.1f}, {la:.1f} | {name} | {wall:.1f} | {100 * frac:.1f} % | {ratio:.2f} |")
    return publish("\n".join(lines), args.out)


if __name__ == "__main__":
    raise SystemExit(main())
