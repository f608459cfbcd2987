"""Paper-compatible run metrics from per-tick records (SPEC 4).

They are computed from what is sampled at decision ticks: idle and CO2 are sums of sampled values,
not integrals (SPEC 4 says why they are biased; the trip-level truth comes from SUMO itself and is
reported under other names).
"""

from __future__ import annotations

import numpy as np

from closedloop.traces import PHASE_EW_GREEN, PHASE_NS_GREEN

METRIC_NAMES = ("cum_idle", "cum_co2", "bus_pct", "switches", "n_ticks")


def run_metrics(
    idle: np.ndarray,  # (T, 2) summed waiting time per direction (NS, EW), s
    co2: np.ndarray,  # (T, 2) summed CO2 emission rate per direction, mg/s
    bus: np.ndarray,  # (T, 2) true bus count per direction
    phase: np.ndarray,  # (T,) decided phase, SUMO codes (0 = NS green, 2 = EW green)
) -> dict[str, float]:
    """SPEC 4: cum_idle, cum_co2 (mg), bus_pct (%), switches, n_ticks of one run."""
    idle, co2, bus, phase = (np.asarray(x) for x in (idle, co2, bus, phase))
    n = phase.shape[0]
    for name, arr in (("idle", idle), ("co2", co2), ("bus", bus)):
        if arr.shape != (n, 2):
            raise ValueError(f"{name} must have shape ({n}, 2) to match phase, got {arr.shape}")
    if n == 0:
        raise ValueError("a run needs at least one decision tick")
    with_bus = bus.sum(axis=1) > 0
    served = ((bus[:, 0] > 0) & (phase == PHASE_NS_GREEN)) | (
        (bus[:, 1] > 0) & (phase == PHASE_EW_GREEN)
    )
    bus_pct = 100.0 * float(served[with_bus].mean()) if with_bus.any() else float("nan")
    return {
        "cum_idle": float(idle.sum(axis=1).sum()),
        "cum_co2": float(co2.sum(axis=1).sum()),
        "bus_pct": bus_pct,
        "switches": int(np.count_nonzero(np.diff(phase) != 0)),
        "n_ticks": int(n),
    }
