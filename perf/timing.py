"""Timers, machine facts and CPU pinning shared by the latency benchmarks.

Compile time is reported apart from the steady state; a figure is the median (and the fastest)
of repeated calls, JAX calls waited on with ``block_until_ready``.
"""

from __future__ import annotations

import contextlib
import os
import platform
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from importlib.metadata import PackageNotFoundError, version
from typing import Any

import numpy as np


def time_jax(fn: Callable, args: Sequence[Any], repeats: int) -> tuple[float, tuple[float, float]]:
    """(compile + first call s, (median, fastest) us of ``repeats`` further calls)."""
    import jax

    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return first, (float(np.median(times)) * 1e6, float(np.min(times)) * 1e6)


def time_numpy(fn: Callable, args: Sequence[Any], repeats: int) -> tuple[float, float]:
    """(median, fastest) microseconds of ``repeats`` calls."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(*args)
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e6, float(np.min(times)) * 1e6


def package_version(name: str) -> str | None:
    try:
        return version(name)
    except PackageNotFoundError:
        return None


def machine_info() -> dict[str, Any]:
    """Platform, versions, the JAX device, x64 and this process's CPU affinity."""
    import jax

    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "python": sys.version.split()[0],
        "jax": jax.__version__,
        "numpy": np.__version__,
        "scipy": package_version("scipy"),
        "pymdp": package_version("inferactively-pymdp"),
        "jax_device": str(jax.devices()[0].device_kind),
        "x64": bool(jax.config.jax_enable_x64),
        "cpu_affinity": sorted(os.sched_getaffinity(0)),
    }


def pin_cpus(spec: str) -> set[int]:
    """Set this process's CPU affinity ('one': the first allowed core, 'all', or ids "0,1")
    before JAX starts its threads; returns the cores used.

    JAX's CPU runtime hands each call between threads, and in a VM a hand-off across cores (a
    wake-up on another vCPU) can cost more than a small decision itself; on one core every
    implementation (numpy, pymdp, aifjax) runs with the same cheap hand-offs.
    """
    allowed = sorted(os.sched_getaffinity(0))
    if spec == "all":
        return set(allowed)
    if spec == "one":
        cpus = {allowed[0]}
    else:
        try:
            cpus = {int(c) for c in spec.split(",") if c.strip()}
        except ValueError:
            msg = f"--cpus: expected 'one', 'all' or core ids like 0,1; got {spec!r}"
            raise SystemExit(msg) from None
        if not cpus or not cpus <= set(allowed):
            raise SystemExit(f"--cpus: {sorted(cpus)} not within the allowed cores {allowed}")
    os.sched_setaffinity(0, cpus)
    return cpus


@contextlib.contextmanager
def pinned(spec: str) -> Iterator[set[int]]:
    """``pin_cpus(spec)`` for the block; the affinity the process started with is restored
    after (a caller in this process, a test, keeps its cores)."""
    started = os.sched_getaffinity(0)
    try:
        yield pin_cpus(spec)
    finally:
        os.sched_setaffinity(0, started)
