"""Curvature under load: how much less the compliant segments bend than the kinematic
model's as the floor's friction grows.

    python benchmarks/compliant_load.py [--out benchmarks] [--figure docs/compliant_load.png]

The paper's prototype (``SnakeModel.paper_robot()``) under the paper's square-wave
valve gait (1/3 Hz, 3.75 psi), kinematic and compliant (``actuator="compliant"``, the
default bending stiffness), on floors whose friction coefficients are the paper's
(Table 2) times a scale of 0 to 4. Each run is 12 s of rk4 at 5e-5 s (the step of the
test that holds the paper-floor figures, ``tests/compliant.rs``); a segment's
amplitude is half its curvature's peak-to-peak swing over the last 6 s.

Writes ``compliant_load.json`` (every amplitude) and the figure: (a) the head and tail
segments' curvature against time on the paper's floor, both models; (b) each
segment's compliant amplitude as a fraction of the kinematic one against the friction
scale.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

import softsnake as ss

GAIT = dict(frequency=1.0 / 3.0, pressure=3.75)
SCALES = [0.0, 0.25, 0.5, 1.0, 2.0, 4.0]
DURATION, SETTLED, DT, RECORD_DT = 12.0, 6.0, 5e-5, 0.01


def run(model: ss.SnakeModel):
    return ss.rollout(model, ss.SquareWaveValves(**GAIT), duration=DURATION, dt=DT, solver="rk4",
                      record_dt=RECORD_DT)


def amplitudes(traj) -> list[float]:
    t, kappa = np.asarray(traj.t), np.asarray(traj.kappa)
    late = kappa[t >= SETTLED]
    return [float(a) for a in 0.5 * (late.max(axis=0) - late.min(axis=0))]


def measure() -> dict:
    base = ss.SnakeModel.paper_robot()
    rows, traces = [], {}
    for s in SCALES:
        floor = base.replace(mu_t=base.mu_t * s, mu_n=base.mu_n * s)
        kin, soft = run(floor), run(floor.replace(actuator="compliant"))
        a_kin, a_soft = amplitudes(kin), amplitudes(soft)
        rows.append(dict(scale=s, kinematic=a_kin, compliant=a_soft,
                         ratio=[c / k for c, k in zip(a_soft, a_kin)]))
        if s == 1.0:
            traces = dict(t=list(np.asarray(kin.t)), kinematic=np.asarray(kin.kappa).T.tolist(),
                          compliant=np.asarray(soft.kappa).T.tolist())
    return dict(gait=GAIT, duration=DURATION, settled=SETTLED, dt=DT, solver="rk4",
                mu_t=base.mu_t, mu_n=base.mu_n, bending_stiffness=base.replace(actuator="compliant")
                .bending_stiffness, rows=rows, traces=traces)


def plot(data: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    tr, t = data["traces"], np.asarray(data["traces"]["t"])
    n_seg = len(tr["kinematic"])
    colours = plt.cm.viridis(np.linspace(0.0, 0.85, n_seg))
    for j, name in [(0, "head segment"), (n_seg - 1, "tail segment")]:
        ax1.plot(t, tr["kinematic"][j], color=colours[j], lw=1.0, ls="--", label=f"{name}, kinematic")
        ax1.plot(t, tr["compliant"][j], color=colours[j], lw=1.5, label=f"{name}, compliant")
    ax1.set(xlabel="time (s)", ylabel="curvature (1/m)", xlim=(data["settled"], data["duration"]),
            title="(a) the paper's floor, 1/3 Hz, 3.75 psi")
    ax1.legend(fontsize=8, loc="lower left")
    scales = [r["scale"] for r in data["rows"]]
    ratio = np.asarray([r["ratio"] for r in data["rows"]])
    for j in range(n_seg):
        ax2.plot(scales, ratio[:, j], "o-", color=colours[j], label=f"segment {j + 1}")
    ax2.axhline(1.0, color="0.6", lw=0.8)
    ax2.axvline(1.0, color="0.6", lw=0.8, ls=":")
    ax2.set(xlabel="friction / the paper's (Table 2)", ylabel="compliant / kinematic amplitude",
            title="(b) amplitude under load")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    p = argparse.ArgumentParser(prog="python benchmarks/compliant_load.py", description=__doc__.split("\n")[0])
    p.add_argument("--out", default="benchmarks", help="folder of compliant_load.json (default: %(default)s)")
    p.add_argument("--figure", default="docs/compliant_load.png", help="the figure (default: %(default)s)")
    args = p.parse_args()
    t0 = time.perf_counter()
    data = measure()
    data["host"] = dict(machine=platform.machine(), load_average=os.getloadavg()[0],
                        seconds=round(time.perf_counter() - t0, 1))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "compliant_load.json").write_text(json.dumps(data, indent=1) + "\n")
    plot(data, Path(args.figure))
    for r in data["rows"]:
        print(f"friction x{r['scale']:<5g} ratio " + " ".join(f"{x:.3f}" for x in r["ratio"]))


if __name__ == "__main__":
    main()
