"""Shared by the bridge tests that start worker processes: the paper scenario, two policies
(switch every third tick; leave SUMO's program running), and the check that no worker process
outlives a test."""

import multiprocessing
import os
from pathlib import Path

import numpy as np
import pytest

from sumo_bridge import TickBatch, action_phases, load_scenario

PAPER = load_scenario("paper")


@pytest.fixture(scope="module")
def paper():
    return load_scenario("paper")


def alternate(batch: TickBatch):
    """Switch every 3rd tick: deterministic, exercises setPhase."""
    return action_phases(PAPER, (batch.tick // 3) % 2)


def leave_light(batch: TickBatch):
    """-1 for every row: SUMO's own program runs, as in the bare runs."""
    return np.full((len(batch.done), 1), -1)


def children() -> set[int]:
    """Live child processes of this process, except multiprocessing's resource tracker."""
    me, out = os.getpid(), set()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        state, ppid = fields[0], int(fields[1])
        if ppid == me and state != "Z" and b"resource_tracker" not in cmdline:
            out.add(int(entry.name))
    return out


@pytest.fixture
def no_orphans():
    before = children()
    yield
    assert multiprocessing.active_children() == [] or all(
        not p.is_alive() for p in multiprocessing.active_children()
    )
    assert children() - before == set()
