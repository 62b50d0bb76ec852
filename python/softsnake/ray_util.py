"""Connecting to Ray, the one place that knows where the cluster is.

``init(address)`` connects to the cluster at ``address``, else to the one named by
the ``RAY_ADDRESS`` environment variable, else starts a local Ray instance on this
machine (``num_cpus`` of its cores). The sweep (:mod:`softsnake.sweep`), the
hyperparameter search (``training.tune``) and the RLlib environments
(:mod:`softsnake.rllib`) all call it, so the same command runs on a laptop and on a
cluster. Ray is an optional extra: ``pip install '.[ray]'`` in the source folder.
"""

from __future__ import annotations

import os
from typing import Any

from .extras import require


def require_ray(feature: str = "Ray support") -> Any:
    """The ``ray`` module, or a ``MissingExtraError`` naming the ray extra."""
    return require("ray", "ray", feature)


def init(
    address: str | None = None,
    num_cpus: int | None = None,
    runtime_env: dict[str, Any] | None = None,
    **kwargs: Any,
) -> dict[str, Any]:
    """Connects to Ray (a no-op if this process is already connected) and returns
    where: ``{"address": ..., "local": bool, "cpus": total CPUs of the cluster}``.

    ``address``: ``"ray://host:10001"`` (Ray Client), ``"host:6379"`` or
    ``"auto"`` (the cluster this machine is part of); ``None`` reads
    ``RAY_ADDRESS`` and, if that is unset, starts a new local instance.
    ``num_cpus`` only applies to a local instance (a cluster has its own)."""
    ray = require_ray()
    if num_cpus is not None and (not isinstance(num_cpus, int) or num_cpus < 1):
        raise ValueError(f"num_cpus must be a positive integer, got {num_cpus!r}")
    address = address or os.environ.get("RAY_ADDRESS") or None
    if not ray.is_initialized():
        kw: dict[str, Any] = {"runtime_env": runtime_env, **kwargs}
        if address is None:
            # a new local instance ("local": never a cluster that `ray start` left
            # on this machine; that one is address "auto"), without a dashboard
            kw.update(num_cpus=num_cpus, include_dashboard=False)
        ray.init(address=address or "local", **kw)
    ctx = ray.get_runtime_context()
    return {
        "address": address or "local",
        "local": address is None,
        "cpus": int(ray.cluster_resources().get("CPU", 0)),
        "node": ctx.get_node_id(),
    }


def assigned_cpus(default: int = 1) -> int:
    """The CPUs Ray gave the task or actor this runs in (``default`` outside Ray)."""
    try:
        import ray  # noqa: PLC0415
    except ImportError:
        return default
    if not ray.is_initialized():
        return default
    cpus = ray.get_runtime_context().get_assigned_resources().get("CPU")
    return max(1, int(round(cpus))) if cpus else default
