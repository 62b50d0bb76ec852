"""Under a memory limit (``RLIMIT_AS``, in a child process): a rollout whose records
do not fit, a huge body outline and thread creation that fails are typed Python
errors naming what to change, never an abort of the interpreter or a
``PanicException``. (The budgets without a limit: ``test_edges.py``.)"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="RLIMIT_AS and /proc/self/status")

# The child raises its own soft limit to "what it has mapped + margin" around each
# call (an unprivileged process may raise it again up to the hard limit) and prints
# one line per call: ok, or the exception's type and message.
CHILD = textwrap.dedent(
    """
    import resource, sys
    import numpy as np
    import softsnake as ss

    def mapped():
        for line in open("/proc/self/status"):
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024

    def limited(margin, call):
        soft, hard = resource.getrlimit(resource.RLIMIT_AS)
        resource.setrlimit(resource.RLIMIT_AS, (mapped() + int(margin), hard))
        try:
            out = call()
            result = "ok"
        except BaseException as e:  # a PanicException too: the parent refuses it
            out, result = None, f"{type(e).__name__}: {e}"
        finally:
            resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
        return out, result

    kind = sys.argv[1]
    m64 = ss.SnakeModel(n_links=64)
    if kind == "records":
        # 10^6 records of 64 links take 2.0 GiB: inside the 4 GiB budget, beyond a 1 GiB limit
        print(limited(2**30, lambda: ss.rollout(m64, ss.Serpentine(), duration=1e6, dt=1.0, record_dt=1.0))[1])
    elif kind == "outline":
        tr = ss.rollout(m64, ss.Serpentine(), duration=0.01, record_dt=0.01)
        call = lambda: ss.body_outline(m64, tr.theta[0], tr.links[0], tr.kappa[0], samples=10**9)
        print(limited(2**26, call)[1])
    elif kind == "threads":
        m = ss.SnakeModel.paper_simulation()
        for margin in [int(sys.argv[2])]:
            trs, result = limited(margin, lambda: ss.rollout_many(m, [ss.Serpentine()] * 4, duration=0.05,
                                                                  num_threads=1000))
            assert trs is None or all(np.isfinite(tr.com).all() for tr in trs)
            print(result)
    elif kind == "batch":
        for margin in [int(sys.argv[2])]:
            def steps():
                b = ss._core.BatchEnv(64, seed=0, num_threads=1000)
                b.spin_wait = True
                b.reset(seed=0)
                obs = [b.step(np.zeros((64, b.action_dim), np.uint8))[0] for _ in range(3)]
                b.close()
                return obs
            obs, result = limited(margin, steps)
            assert obs is None or all(np.isfinite(o).all() for o in obs)
            print(result)
    """
)

#: What a call under the limit may raise: a typed error (a thread that cannot start
#: is a RuntimeError or, from the core's pool, a ValueError).
TYPED = ("ok", "ValueError: ", "RuntimeError: ", "MemoryError")


def run_child(kind: str, *args: int) -> list[str]:
    cmd = [sys.executable, "-c", CHILD, kind, *map(str, args)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, f"the child died (rc {p.returncode}): {p.stderr[-2000:]}"
    assert "PanicException" not in p.stdout + p.stderr, p.stdout + p.stderr
    lines = p.stdout.splitlines()
    assert lines and all(line.startswith(TYPED) for line in lines), lines
    return lines


def test_records_beyond_the_memory_limit_are_refused_by_name_at_the_start():
    # before: the rollout grew its records until an allocation failed and aborted (rc 134)
    (line,) = run_child("records")
    assert line.startswith("ValueError: ") and "`record_dt`" in line and "could not be allocated" in line, line


def test_a_huge_body_outline_under_the_limit_is_refused_by_name():
    (line,) = run_child("outline")
    assert line.startswith("ValueError: ") and "`samples`" in line, line


#: Address space left to a call, bytes: no room for a thread's stack (2 MiB), room
#: for the call's own thread but not for a pool of two, room for all of them.
MARGINS = [2**18, 5 * 2**19, 2**22, 2**25]


@pytest.mark.parametrize("margin", MARGINS)
def test_threads_that_cannot_start_under_the_limit_are_typed_errors(margin):
    # rollout_many asks for 1000 threads: capped at the CPUs, each a 2 MiB stack
    (line,) = run_child("threads", margin)
    assert line == "ok" or "thread" in line, line
    if margin == MARGINS[0]:
        assert line.startswith("RuntimeError: could not start a thread"), line
    if margin == MARGINS[-1]:
        assert line == "ok", line


@pytest.mark.parametrize("margin", [MARGINS[0], MARGINS[-1]])
def test_a_batch_whose_threads_cannot_start_steps_on_fewer_or_refuses_by_name(margin):
    # the batch's pool and spinning helpers that cannot start leave the work to those that did
    (line,) = run_child("batch", margin)
    assert line == "ok" or "thread" in line, line
