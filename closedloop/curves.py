"""Learning curves of the Q-learners: one row per training episode, as CSV and as a three-panel
PNG."""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from closedloop.files import atomic_write

CURVE_FIELDS = (
    "episode", "seed", "epsilon", "reward", "cum_idle", "n_ticks", "loss", "updates", "wall_s",
)  # fmt: skip
# A network's curve adds RESCO's mean delay per vehicle (traffic_control.idqn)
NETWORK_CURVE_FIELDS = (*CURVE_FIELDS[:4], "delay_mean", *CURVE_FIELDS[4:])


def write_curve_csv(
    path: Path, rows: Sequence[dict[str, Any]], fields: Sequence[str] = CURVE_FIELDS
) -> None:
    """The curve as CSV (header `fields`), written atomically."""
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=fields)
    writer.writeheader()
    writer.writerows(rows)
    atomic_write(path, text.getvalue())


def write_curve_png(path: Path, rows: Sequence[dict[str, Any]], title: str) -> None:
    """Cumulative idle, reward and epsilon per episode, with a moving mean once there are 10."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = np.array([r["episode"] for r in rows])
    fig, axes = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
    for ax, key, label in zip(
        axes,
        ("cum_idle", "reward", "epsilon"),
        ("cumulative idle (s)", "episode reward", "epsilon"),
        strict=True,
    ):
        y = np.array([r[key] for r in rows], float)
        ax.plot(ep, y, lw=0.8, alpha=0.5 if key != "epsilon" else 1.0)
        if key != "epsilon" and len(y) >= 10:
            k = max(len(y) // 20, 5)
            smooth = np.convolve(y, np.ones(k) / k, mode="valid")
            ax.plot(ep[k - 1 :], smooth, lw=1.5, label=f"{k}-episode mean")
            ax.legend(loc="best", fontsize=8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("episode")
    axes[0].set_title(title)
    fig.tight_layout()
    try:
        atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=100, format="png"))
    finally:
        plt.close(fig)
