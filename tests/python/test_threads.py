"""Environments shared by Python threads: calls take turns and never return
another call's data, ``close()`` during a step waits for it, and a fork taken
while another thread steps gives a child that works."""

from __future__ import annotations

import multiprocessing as mp
import sys
import threading

import numpy as np
import pytest

import softsnake._core as core
from softsnake.envs import SoftSnakeEnv, SoftSnakeVectorEnv
from softsnake.sb3 import SoftSnakeVecEnv

N_ENVS = 256
THREADS = 4
STEPS = 15


def _valve_slice(env) -> slice:
    return env.observation_structure["valves"]


def _run_threads(target, n=THREADS):
    errors: list[BaseException] = []

    def guarded(k):
        try:
            target(k)
        except BaseException as e:  # noqa: BLE001 - reported by the test
            errors.append(e)

    threads = [threading.Thread(target=guarded, args=(k,)) for k in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
        assert not t.is_alive(), "a thread hung"
    return errors


@pytest.mark.parametrize("kind", ["vector", "core"])
def test_threads_stepping_one_env_take_turns_and_get_their_own_results(kind):
    n = 4096  # steps long enough for the threads' calls to overlap
    if kind == "vector":
        env = SoftSnakeVectorEnv(n, randomize=False, num_threads=2)
        env.reset(seed=0)
        valves = _valve_slice(env)
    else:
        env = core.BatchEnv(n, seed=0, num_threads=2)
        env.reset(seed=0)
        valves = {name: slice(a, b) for name, a, b in env.obs_slices}["valves"]
    actions = [np.full((n, 8), k % 2, np.uint8) for k in range(THREADS)]
    wrong = []

    def stepper(k):
        for _ in range(STEPS):
            obs, *_ = env.step(actions[k])
            # the observation holds the valve states this call set
            if not np.array_equal(obs[:, valves], actions[k].astype(np.float32)):
                wrong.append(k)

    assert _run_threads(stepper) == []
    assert wrong == [], f"{len(wrong)} steps returned another call's observations"
    env.close()


@pytest.mark.parametrize("kind", ["vector", "sb3", "single", "core"])
def test_four_threads_end_where_a_serial_run_of_as_many_steps_ends(kind):
    def make():
        if kind == "vector":
            return SoftSnakeVectorEnv(N_ENVS, randomize=False, num_threads=2)
        if kind == "sb3":
            return SoftSnakeVecEnv(num_envs=N_ENVS, seed=0, randomize=False, num_threads=2)
        if kind == "single":
            return SoftSnakeEnv(randomize=False)
        return core.BatchEnv(N_ENVS, seed=0, num_threads=2)

    a = np.ones((1 if kind == "single" else N_ENVS, 8), np.uint8)
    act = a[0] if kind == "single" else a

    def start(env):
        if kind in ("vector", "single"):
            env.reset(seed=0)
        else:
            env.reset() if kind == "sb3" else env.reset(seed=0)

    def state(env):
        batch = env.batch if kind != "core" else env
        return np.array([batch.render_state(i)["links"] for i in range(batch.num_envs)])

    shared = make()
    start(shared)
    errors = _run_threads(lambda k: [shared.step(act) for _ in range(STEPS)])
    assert errors == [], errors
    serial = make()
    start(serial)
    for _ in range(THREADS * STEPS):
        serial.step(act)
    np.testing.assert_array_equal(state(shared), state(serial))


def test_close_while_another_thread_steps_waits_for_the_step():
    for make in (
        lambda: SoftSnakeVectorEnv(N_ENVS, num_threads=2),
        lambda: SoftSnakeVecEnv(num_envs=N_ENVS, seed=0, num_threads=2),
    ):
        env = make()
        env.reset()
        a = np.zeros((N_ENVS, 8), np.uint8)
        started = threading.Event()
        outcomes: list[str] = []

        def stepper(env=env, a=a, started=started, outcomes=outcomes):
            for _ in range(200):
                started.set()
                try:
                    env.step(a)
                    outcomes.append("stepped")
                except RuntimeError as e:
                    assert "closed" in str(e), e
                    outcomes.append("closed")
                    return

        t = threading.Thread(target=stepper)
        t.start()
        started.wait(10)
        env.close()
        t.join(60)
        assert not t.is_alive()
        assert outcomes[-1] == "closed" and "stepped" in outcomes


def _child_steps(env, q):
    try:
        for _ in range(3):
            env.step(np.zeros((N_ENVS, 8), np.uint8))
        q.put("ok")
    except BaseException as e:  # noqa: BLE001 - reported to the parent
        q.put(repr(e))


@pytest.mark.skipif(sys.platform != "linux", reason="fork start method")
def test_a_fork_taken_while_another_thread_steps_gives_a_working_child():
    env = SoftSnakeVectorEnv(N_ENVS, num_threads=2)
    env.reset(seed=1)
    stop = threading.Event()
    a = np.zeros((N_ENVS, 8), np.uint8)

    def stepper():
        while not stop.is_set():
            env.step(a)

    t = threading.Thread(target=stepper)
    t.start()
    ctx = mp.get_context("fork")
    results = []
    try:
        for _ in range(3):
            q = ctx.Queue()
            p = ctx.Process(target=_child_steps, args=(env, q))
            p.start()
            p.join(timeout=60)
            assert not p.is_alive(), "the forked child hung"
            results.append(q.get(timeout=5))
    finally:
        stop.set()
        t.join(60)
    assert results == ["ok"] * 3
