"""A run's full-rate per-cycle trace (``run``/``hil --trace FILE.csv|FILE.mcap``), beside the
decimated telemetry: every control cycle's plan, estimate, readings, forces and Eq. 10 cable
forces, on the controller clock.

CSV: one row per cycle (:func:`trace_columns`). MCAP (the ``mcap`` package): one JSON message per
cycle on the topic ``/<robot>/trace`` with a JSON Schema, ``log_time`` = the cycle's controller
time in ns (simulated time in lockstep HIL), so Foxglove and PlotJuggler plot it beside a
recording.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cableloop.controller.loop import CycleRecord

__all__ = ["trace_columns", "trace_messages", "write_trace", "TRACE_FORMATS", "TRACE_SCHEMA"]

TRACE_FORMATS = (".csv", ".mcap")

_NUM: dict[str, Any] = {"type": ["number", "null"]}


def _vec(desc: str) -> dict[str, Any]:
    return {"type": "array", "items": _NUM, "description": desc}


TRACE_SCHEMA: dict[str, Any] = {
    "title": "cableloop.trace", "type": "object",
    "description": "one control cycle on the controller clock, SI units",
    "properties": {"cycle": {"type": "integer"}, "t": {**_NUM, "description": "s"},
                   "tau": {**_NUM, "description": "s, plan time"}, "force_mode": {"type": "boolean"},
                   "p_plan": _vec("m"), "p_est": _vec("m"), "v_est": _vec("m/s"), "lm": _vec("m"),
                   "delta": _vec("m"), "fm": _vec("N"), "fa": _vec("N, Eq. 10"), "fb": _vec("N, Eq. 10"),
                   "p_true": _vec("m, the plant's (hil)")},
}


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


def _has_truth(rec: CycleRecord, truth_p: Sequence[np.ndarray] | np.ndarray | None) -> bool:
    return truth_p is not None and len(truth_p) >= len(rec.t)


def trace_messages(rec: CycleRecord, truth_p: Sequence[np.ndarray] | np.ndarray | None = None
                   ) -> Iterator[dict[str, Any]]:
    """One dict per cycle (:data:`TRACE_SCHEMA`): the MCAP trace's messages."""
    truth = _has_truth(rec, truth_p)
    for k in range(len(rec.t)):
        n = len(rec.fm[k])
        tens = rec.tension_pred[k]
        m: dict[str, Any] = {"cycle": k + 1, "t": float(rec.t[k]), "tau": float(rec.tau[k]),
                             "force_mode": bool(rec.force[k])}
        for name, arr in (("p_plan", rec.p_plan[k]), ("p_est", rec.p_est[k]), ("v_est", rec.v_est[k]),
                          ("lm", rec.lm[k]), ("delta", rec.delta[k]), ("fm", rec.fm[k]), ("fa", tens[:n]),
                          ("fb", tens[n:])):
            m[name] = [float(v) if np.isfinite(v) else None for v in arr]
        if truth:
            m["p_true"] = [float(v) for v in truth_p[k]]  # type: ignore[index]
        yield m


def write_trace(rec: CycleRecord, path: str | Path, truth_p: Sequence[np.ndarray] | np.ndarray | None = None,
                robot: str = "cableloop") -> int:
    """Write every cycle of ``rec`` (m, m/s, N, s) to ``path`` (CSV or MCAP by suffix); ``truth_p``:
    the plant's end-effector position per cycle (HIL only). Returns the cycles written."""
    if Path(path).suffix.lower() == ".mcap":
        return _write_mcap(rec, path, truth_p, robot)
    rows = len(rec.t)
    if rows == 0:
        Path(path).write_text(",".join(trace_columns(0, 0, False)) + "\n")
        return 0
    d, n = len(rec.p_plan[0]), len(rec.fm[0])
    truth = _has_truth(rec, truth_p)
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


def _write_mcap(rec: CycleRecord, path: str | Path, truth_p: Sequence[np.ndarray] | np.ndarray | None,
                robot: str) -> int:
    from mcap.writer import Writer

    rows = 0
    with open(path, "wb") as fh:
        w: Any = Writer(fh)  # mcap's writer is partly unannotated
        w.start(profile="", library="cableloop")
        sid = w.register_schema("cableloop.trace", "jsonschema", json.dumps(TRACE_SCHEMA).encode())
        ch = w.register_channel(f"/{robot}/trace", "json", sid, {"clock": "controller"})
        for m in trace_messages(rec, truth_p):
            ns = max(0, int(round(m["t"] * 1e9)))
            rows += 1
            w.add_message(ch, ns, json.dumps(m, allow_nan=False, separators=(",", ":")).encode(), ns, rows)
        w.finish()
    return rows
