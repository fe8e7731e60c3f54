"""PNG of a run: path vs plan, tracking error, predicted cable tensions, forces."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cableloop.controller.loop import Controller

__all__ = ["plot_run"]


def plot_run(ctrl: Controller, truth_p: np.ndarray | None, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = ctrl.rec
    t = np.asarray(r.t) - r.t[0]
    plan, est = np.asarray(r.p_plan), np.asarray(r.p_est)
    fig, ax = plt.subplots(2, 2, figsize=(11, 8))
    a = ax[0, 0]
    a.plot(plan[:, 0], plan[:, 1], "k--", lw=1, label="plan")
    a.plot(est[:, 0], est[:, 1], lw=1, label="estimate")
    if truth_p is not None and len(truth_p) == len(t):
        a.plot(truth_p[:, 0], truth_p[:, 1], lw=0.8, label="truth (sim)")
    hull = np.vstack([ctrl.mech.a, ctrl.mech.b])[:, :2]
    a.plot(hull[:, 0], hull[:, 1], "r^", label="pulleys")
    a.set_aspect("equal")
    a.set_xlabel("x (m)")
    a.set_ylabel("y (m)")
    a.set_title("end-effector path")
    a.legend(fontsize=8)
    a = ax[0, 1]
    a.plot(t, 1e6 * np.linalg.norm(est - plan, axis=1), lw=0.8, label="|estimate - plan|")
    if truth_p is not None and len(truth_p) == len(t):
        a.plot(t, 1e6 * np.linalg.norm(truth_p - plan, axis=1), lw=0.8, label="|truth - plan|")
        a.plot(t, 1e6 * np.linalg.norm(truth_p - est, axis=1), lw=0.8, label="|truth - estimate|")
    a.set_yscale("log")
    a.set_xlabel("t (s)")
    a.set_ylabel("µm")
    a.set_title("tracking and estimation error")
    a.legend(fontsize=8)
    a = ax[1, 0]
    tp = np.asarray(r.tension_pred)
    n = ctrl.mech.n
    for i in range(n):
        a.plot(t, tp[:, i], lw=0.8, label=f"fa{i + 1}")
        a.plot(t, tp[:, n + i], lw=0.8, ls="--", label=f"fb{i + 1}")
    a.axhline(0, color="k", lw=0.8)
    a.axhline(ctrl.control.tension_margin, color="r", lw=0.8, ls=":", label="margin")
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
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
