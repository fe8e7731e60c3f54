"""PNGs of planning: a plan (the path, the speed along it, the cable forces of Eq. 10 against the
margin and the actuator forces of Eq. 11 against their limit, the binding constraint shaded per
part) and the map of the shortest move time over the workspace."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from cableloop.controller.planner import GeometricPath, Plan, PlanLimits, optimal_duration
from cableloop.errors import ConfigError, InfeasibleError
from cableloop.mechanism.dynamics import actuator_force, dynamic_cable_forces
from cableloop.mechanism.geometry import Mechanism

__all__ = ["plot_plan", "plot_move_time_map"]


def plot_plan(mech: Mechanism, lim: PlanLimits, pl: Plan, out: Path, dt: float = 1e-3) -> Path:
    """Write the figure of ``pl`` (sampled every ``dt`` from the spline ``hil --csv`` runs)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    traj = pl.trajectory()
    t = np.arange(0.0, traj.duration + 0.5 * dt, dt)
    s = traj.sample(t)
    fa, fb = dynamic_cable_forces(mech, s.p, s.a)
    fm = actuator_force(mech, s.p, s.v, s.a)
    fig, ax = plt.subplots(2, 2, figsize=(11, 7.5), constrained_layout=True)
    a = ax[0, 0]
    a.plot(mech.a[:, 0], mech.a[:, 1], "r^", mech.b[:, 0], mech.b[:, 1], "bv")
    a.plot(s.p[:, 0], s.p[:, 1], "k-", lw=1.2)
    a.plot(s.p[0, 0], s.p[0, 1], "go", label="start")
    a.plot(s.p[-1, 0], s.p[-1, 1], "rs", label="end")
    a.set_aspect("equal")
    a.set_xlabel("x (m)")
    a.set_ylabel("y (m)")
    a.legend(fontsize=8)
    a.set_title(f"path, {pl.length:.3f} m" + (" (x-y)" if mech.d == 3 else ""))
    a = ax[0, 1]
    a.plot(t, np.linalg.norm(s.v, axis=-1), label="|ṗ| (m/s)")
    a.plot(t, np.linalg.norm(s.a, axis=-1) / 10.0, label="|p̈| / 10 (m/s²)")
    a.set_xlabel("t (s)")
    a.legend(fontsize=8)
    a.set_title(f"{pl.duration:.3f} s (rigid optimum {pl.rigid_duration:.3f} s, smoothing {pl.smooth:g} s)")
    a = ax[1, 0]
    for i in range(mech.n):
        a.plot(t, fa[:, i], lw=1, label=f"fa{i + 1}")
        a.plot(t, fb[:, i], lw=1, ls="--", label=f"fb{i + 1}")
    a.axhline(lim.margin, color="r", lw=0.8, label=f"margin {lim.margin:g} N")
    a.set_xlabel("t (s)")
    a.set_ylabel("N")
    a.legend(fontsize=7, ncol=2)
    a.set_title(f"cable forces (Eq. 10), min {pl.min_cable_force:.3f} N ({pl.min_cable})")
    a = ax[1, 1]
    for i in range(mech.n):
        a.plot(t, fm[:, i], lw=1, label=f"fm{i + 1}")
    a.set_xlabel("t (s)")
    a.set_ylabel("N")
    a.legend(fontsize=7)
    a.set_title(f"actuator forces (Eq. 11), max |fm| {pl.max_actuator_force:.2f} N (limit {lim.force_limit:g} N)")
    colours: dict[str, str] = {}
    for b in pl.binding:
        c = colours.setdefault(b["constraint"], f"C{len(colours) % 10}")
        for a in (ax[0, 1], ax[1, 0], ax[1, 1]):
            a.axvspan(b["from_t"], b["to_t"], color=c, alpha=0.08)
    ax[0, 1].text(0.01, 0.98, "binding: " + ", ".join(colours), transform=ax[0, 1].transAxes, va="top", fontsize=7)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_move_time_map(mech: Mechanism, lim: PlanLimits, out: Path, n: int = 21,
                       progress: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Map of the shortest feasible straight move time from the reference to each point of the
    workspace (the rigid time-optimal duration, TOPP-RA; a smoothed plan adds about ``lim.smooth``):
    a ``n``×``n`` grid over the planar workspace or the z = 0 slice. Returns the figure's file name and
    the extremes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs = np.linspace(-mech.size, mech.size, n)
    T = np.full((n, n), np.nan)
    for j, y in enumerate(xs):
        for i, x in enumerate(xs):
            p = np.array([x, y] if mech.d == 2 else [x, y, 0.0])
            if np.linalg.norm(p - mech.p_ref) <= 1e-9:
                T[j, i] = 0.0
            else:
                try:
                    T[j, i] = optimal_duration(mech, GeometricPath(np.stack([mech.p_ref, p])), lim)
                except (InfeasibleError, ConfigError):
                    pass
            if progress is not None:
                progress(1)
    fig, ax = plt.subplots(figsize=(5.2, 4.4), constrained_layout=True)
    X, Y = np.meshgrid(xs, xs, indexing="xy")
    c = ax.contourf(X, Y, T, levels=20, cmap="magma_r")
    fig.colorbar(c, ax=ax, label="shortest move time (s)")
    ax.plot(mech.a[:, 0], mech.a[:, 1], "r^", mech.b[:, 0], mech.b[:, 1], "bv")
    ax.plot(*mech.p_ref[:2], "w+", ms=10)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"time-optimal move from the reference, cable forces ≥ {lim.margin:g} N"
                 + (", z = 0" if mech.d == 3 else ""), fontsize=9)
    name = "move_time_map.png"
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    ok = np.isfinite(T)
    return {"figure": name, "points": int(ok.sum()), "max_s": float(np.max(T[ok])) if ok.any() else None,
            "min_s": float(np.min(T[ok])) if ok.any() else None}
