"""Threads after fork: a batch that has stepped on its thread pool (rayon's, or
the spinning helpers of ``spin_wait``) in the parent keeps working in a forked
child (SB3's SubprocVecEnv forks), and gives the same numbers."""

from __future__ import annotations

import multiprocessing as mp
import sys

import numpy as np
import pytest

import softsnake._core as core


def _steps(b, k):
    acts = np.random.default_rng(1).integers(0, 2, (k, b.num_envs, b.action_dim)).astype(np.uint8)
    return np.stack([b.step(a)[0] for a in acts])


def _child(b, q):
    q.put(_steps(b, 5))


@pytest.mark.skipif(sys.platform != "linux", reason="fork start method")
@pytest.mark.parametrize("spin_wait", [False, True])
def test_batch_steps_after_fork_without_hanging(spin_wait):
    b = core.BatchEnv(16, seed=3, num_threads=2)
    b.spin_wait = spin_wait
    assert b.spin_wait == spin_wait
    b.reset(seed=3)
    _steps(b, 3)  # the pool has run in the parent
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    p = ctx.Process(target=_child, args=(b, q))
    p.start()
    p.join(timeout=60)
    assert not p.is_alive(), "the forked child hung on the parent's thread pool"
    child = q.get(timeout=5)
    assert p.exitcode == 0
    # the parent, continuing from the same state, computes the same steps
    np.testing.assert_array_equal(child, _steps(b, 5))
