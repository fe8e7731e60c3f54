"""PNG of a run: position per axis (plan, estimate, truth), tracking and estimation error,
predicted cable forces against the margin, actuator forces; the run's settings as title."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cableloop.controller.loop import RunOutcome

__all__ = ["plot_run"]

_FLOOR = 1e-3  # µm: errors below this (exact zeros before the plan starts) are drawn at it


def _log_errors(a: Any, t: np.ndarray, series: list[tuple[str, np.ndarray]]) -> None:
    """Errors (µm) on a log axis scaled to what the run shows, not to an exact zero."""
    pos = np.concatenate([s[s > 0] for _, s in series]) if series else np.array([])
    lo = max(_FLOOR, float(np.percentile(pos, 1)) * 0.5) if pos.size else _FLOOR
    for label, s in series:
        a.plot(t, np.maximum(s, lo), lw=0.8, label=f"{label} (RMS {np.sqrt(np.mean(s ** 2)):.3g} µm)")
    a.set_yscale("log")
    a.set_ylim(bottom=lo)


def plot_run(run: RunOutcome, truth_p: np.ndarray | None, out: Path, title: str | None = None) -> Path:
    """Write the figure of a run (``truth_p``: the simulator's positions per cycle)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = run.record
    t = np.asarray(r.t) - r.t[0]
    plan, est = np.asarray(r.p_plan), np.asarray(r.p_est)
    truth = truth_p if truth_p is not None and len(truth_p) == len(t) else None
    active = np.asarray(r.force, dtype=bool)  # cycles of the plan (FORCE mode)
    d, n = run.mech.d, run.mech.n
    fig, ax = plt.subplots(2, 2, figsize=(12, 8))
    a = ax[0, 0]
    for j, name in enumerate("xyz"[:d]):
        line = a.plot(t, 1e3 * plan[:, j], "--", lw=1.2, label=f"{name} plan")[0]
        a.plot(t, 1e3 * est[:, j], lw=0.8, color=line.get_color(), alpha=0.7, label=f"{name} estimate")
        if truth is not None:
            a.plot(t, 1e3 * truth[:, j], ":", lw=1.0, color="k", label=f"{name} truth" if j == 0 else None)
    a.set_xlabel("t (s)")
    a.set_ylabel("position (mm)")
    a.set_title("end-effector position per axis")
    a.legend(fontsize=7, ncol=d)
    a = ax[0, 1]
    tt = t[active] if active.any() else t
    sel = active if active.any() else slice(None)
    series = [("|estimate − plan|", 1e6 * np.linalg.norm(est[sel] - plan[sel], axis=1))]
    if truth is not None:
        series += [("|truth − plan|", 1e6 * np.linalg.norm(truth[sel] - plan[sel], axis=1)),
                   ("|truth − estimate|", 1e6 * np.linalg.norm(truth[sel] - est[sel], axis=1))]
    _log_errors(a, tt, series)
    a.set_xlabel("t (s)")
    a.set_ylabel("µm")
    a.set_title("tracking and estimation error (while the plan runs)")
    a.legend(fontsize=7)
    a = ax[1, 0]
    tp = np.asarray(r.tension_pred)
    for i in range(n):
        a.plot(t, tp[:, i], lw=0.8, label=f"fa{i + 1}")
        a.plot(t, tp[:, n + i], lw=0.8, ls="--", label=f"fb{i + 1}")
    margin = run.control.tension_margin
    a.axhline(margin, color="r", lw=1.0, ls=":", label=f"margin {margin:g} N")
    a.axhline(0, color="k", lw=0.6)
    a.set_xlabel("t (s)")
    a.set_ylabel("N")
    a.set_title("predicted cable forces (Eq. 10)")
    a.legend(fontsize=7, ncol=2)
    a = ax[1, 1]
    fm = np.asarray(r.fm)
    for i in range(n):
        a.plot(t, fm[:, i], lw=0.8, label=f"fm{i + 1}")
    a.set_xlabel("t (s)")
    a.set_ylabel("N")
    a.set_title("commanded actuator forces")
    a.legend(fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
