"""The Rust core against the independent numpy/scipy reference (reference_model.py),
on short rollouts that exercise both models, bias, phase, amplitude scale and N."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import numpy as np
import pytest

import softsnake as ss

sys.path.insert(0, str(Path(__file__).resolve().parent))
reference_rollout = importlib.import_module("reference_model").reference_rollout

#: Agreement required between the core and the reference (absolute; m, rad, 1/m).
#: Holds the README's claim (Tests section, reference_model.py) "it matches ... the
#: core to 9e-13": measured 8.6e-13 (heading/theta of complete_n5), asserted within 2.3x.
CORE_ATOL = 2e-12

CASES = [
    # name, model kwargs, gait kwargs, duration
    ("complete_n5", dict(n_links=5, l1=0.008, l2=0.04, mass=0.03, inertia=8e-6, mu_t=0.1, mu_n=0.7,
                         friction_eps=2e-3),
     dict(amplitude=18.0, omega=2.5, bias=[0.5, -0.2, 0.0, 1.0], phase=[0.0, 0.2, -0.1, 0.0]), 1.5),
    ("simplified_n3", dict(n_links=3, l1=0.0, l2=0.05, mass=0.2, inertia=4e-5, mu_t=0.05, mu_n=0.5,
                           friction_eps=5e-3),
     dict(amplitude=10.0, omega=3.0, amplitude_scale=[1.0, 0.8]), 1.5),
    ("long_n12", dict(n_links=12, l1=0.002, l2=0.02, mass=0.02, inertia=1e-6, mu_t=0.1, mu_n=0.9,
                      friction_eps=3e-3),
     dict(amplitude=12.0, omega=2.0, delta=0.5), 1.0),
]


@pytest.mark.parametrize(("name", "mkw", "gkw", "duration"), CASES, ids=[c[0] for c in CASES])
def test_core_matches_reference(name, mkw, gkw, duration):
    model = ss.SnakeModel(**mkw, gravity=9.81, friction="tanh")
    n = model.n_links
    gait = ss.Serpentine(**gkw)
    traj = ss.rollout(model, gait, duration=duration, dt=1e-2, solver="dopri5", record_dt=0.25,
                      rtol=1e-10, atol=1e-13)
    ref_model = dict(mkw, gravity=9.81, friction="tanh")
    delta = gkw.get("delta", 2 * np.pi / n)
    ref_gait = dict(kind="serpentine", amplitude=gkw["amplitude"], omega=gkw["omega"], delta=delta,
                    bias=gkw.get("bias", 0.0), phase=gkw.get("phase", 0.0),
                    amplitude_scale=gkw.get("amplitude_scale", 1.0))
    ref = reference_rollout(ref_model, ref_gait, traj.t, rtol=1e-10, atol=1e-12)
    for key in ("com", "heading", "theta", "links", "kappa"):
        err = np.max(np.abs(np.asarray(getattr(traj, key)) - np.asarray(ref[key])))
        print(f"{name} {key}: max |core - reference| = {err:.2e}")
        assert err < CORE_ATOL, (name, key, err)
