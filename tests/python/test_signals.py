"""Ctrl-C during a long call: the core stops within a fraction of a second and
the call raises Python's own ``KeyboardInterrupt`` (not a panic, and not only
after the call would have ended)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

# a child process runs one long call, tells the parent when it started, and
# reports what the call raised and how long after the signal
CHILD = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    import softsnake as ss
    m = ss.SnakeModel.paper_simulation()
    kind = sys.argv[1]
    if kind == "step":
        # one step of 20,000 snakes at 0.1 ms physics: 10^7 snake substeps
        b = ss._core.BatchEnv(20000, seed=0, overrides={"physics_dt": 1e-4})
    print("start", flush=True)
    t0 = time.perf_counter()
    try:
        if kind == "rollout":
            ss.rollout(m, ss.Serpentine(), duration=3000.0, dt=1e-3, record_dt=1000.0)
        elif kind == "many":
            ss.rollout_many(m, [ss.Serpentine()] * 4, duration=2000.0, dt=1e-3, record_dt=1000.0)
        elif kind == "models":
            ss.rollout_models([m] * 4, ss.Serpentine(), duration=2000.0, dt=1e-3, record_dt=1000.0)
        elif kind == "periodic":
            # from rest at the tightest tolerance: far from converged after a second
            ss.periodic_many(m, [ss.SquareWaveValves(frequency=f) for f in (0.3, 0.5, 0.7, 0.9)],
                             dt=1e-5, solver="euler", tol=1e-15, max_duration=1e4)
        else:
            try:
                b.step(np.zeros((20000, b.action_dim), dtype=np.uint8))
                print("finished", time.perf_counter() - t0, flush=True)
            except KeyboardInterrupt:
                t_int = time.perf_counter()
                # the batch stays usable: a reset, then steps again
                try:
                    b.step(np.zeros((20000, b.action_dim), dtype=np.uint8))
                    raise AssertionError("a step after the interrupted one was not refused")
                except ValueError as e:
                    assert "reset" in str(e), e
                b.reset(seed=1)
                print("interrupted", t_int, "reset", flush=True)
                sys.exit(0)
        print("finished", time.perf_counter() - t0, flush=True)
    except KeyboardInterrupt:
        print("interrupted", time.perf_counter(), flush=True)
    """
)


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
@pytest.mark.parametrize("kind", ["rollout", "many", "models", "periodic", "step"])
def test_ctrl_c_stops_a_long_call_with_keyboard_interrupt(kind):
    p = subprocess.Popen(
        [sys.executable, "-c", CHILD, kind], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert p.stdout.readline().strip() == "start"
    time.sleep(1.0)  # well inside the call (the whole call takes minutes)
    sent = time.perf_counter()
    os.kill(p.pid, signal.SIGINT)
    out, err = p.communicate(timeout=60)
    words = out.split()
    assert words and words[0] == "interrupted", (out, err)
    # perf_counter is system-wide monotonic on Linux: the child's clock is ours
    response = float(words[1]) - sent
    print(f"{kind}: KeyboardInterrupt {response * 1e3:.0f} ms after SIGINT")
    assert response < 0.2, response
    assert "PanicException" not in err
