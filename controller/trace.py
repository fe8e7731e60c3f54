"""A run's full-rate per-cycle trace as CSV (``run``/``hil --trace FILE.csv``), beside the
decimated telemetry: every control cycle's plan, estimate, readings, forces and Eq. 10 cable
forces, on the controller clock."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cableloop.controller.loop import CycleRecord

__all__ = ["trace_columns", "write_trace"]


def trace_columns(d: int, n: int, truth: bool) -> list[str]:
    """Column names: the time stamps, then per coordinate (x, y[, z]) and per actuator (1..n)."""
    axes = "xyz"[:d]
    cols = ["cycle", "t_s", "tau_s", "force_mode"]
    for name in ("p_plan", "p_est", "v_est"):
        cols += [f"{name}_{a}" for a in axes]
    for name in ("lm", "delta", "fm", "fa", "fb"):
        cols += [f"{name}_{i}" for i in range(1, n + 1)]
    if truth:
        cols += [f"p_true_{a}" for a in axes]
    return cols


def write_trace(rec: CycleRecord, path: str | Path, truth_p: Sequence[np.ndarray] | np.ndarray | None = None) -> int:
    """Write every cycle of ``rec`` (m, m/s, N, s) to ``path``; ``truth_p``: the plant's end-effector
    position per cycle (HIL only). Returns the rows written."""
    rows = len(rec.t)
    if rows == 0:
        Path(path).write_text(",".join(trace_columns(0, 0, False)) + "\n")
        return 0
    d, n = len(rec.p_plan[0]), len(rec.fm[0])
    truth = truth_p is not None and len(truth_p) >= rows
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(trace_columns(d, n, truth))
        for k in range(rows):
            tens = rec.tension_pred[k]
            row: list[object] = [k + 1, repr(rec.t[k]), repr(rec.tau[k]), int(rec.force[k])]
            for arr in (rec.p_plan[k], rec.p_est[k], rec.v_est[k], rec.lm[k], rec.delta[k], rec.fm[k],
                        tens[:n], tens[n:]):
                row += [repr(float(v)) for v in arr]
            if truth:
                row += [repr(float(v)) for v in truth_p[k]]  # type: ignore[index]
            w.writerow(row)
    return rows
