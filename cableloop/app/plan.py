"""``cableloop plan``: the fastest timing of a path that keeps every cable taut."""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from cableloop.app import compose
from cableloop.controller.plan_limits import HEADROOM, SMOOTH
from cableloop.errors import ConfigError
from cableloop.jsonio import emit

__all__ = ["configure"]


def configure(p: argparse.ArgumentParser) -> None:
    p.description = ("Time-optimal timing of a geometric path (TOPP-RA) under the model's limits: every cable "
                     "force of Eq. 10 >= margin, actuator forces (Eq. 11) and stroke within the config's limits, "
                     "speeds bounded; smoothed so the plan does not ring the cables, then checked by the pre-flight. "
                     "Writes a t,x,y[,z] waypoint file for hil --csv / run --csv.")
    p.add_argument("config", help="TOML config file")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--path", metavar="FILE.csv", help="waypoints without time, header x,y[,z] (m): a spline "
                   "through them (closed when the first and last coincide)")
    g.add_argument("--to", metavar="X,Y[,Z]", help="a straight move from the reference position to this point (m)")
    p.add_argument("--out", required=True, metavar="TRAJ.csv", help="the timed plan, header t,x,y[,z] (s, m)")
    p.add_argument("--margin", type=float, default=None,
                   help=f"N, the least cable force (default: tension_margin + {HEADROOM:g} N)")
    p.add_argument("--smooth", type=float, default=None,
                   help=f"s, the smoothing window of the timing (default {SMOOTH:g}; 0: the bang-bang optimum, "
                        "which rings the elastic cables)")
    p.add_argument("--jerk", type=float, default=None, metavar="J",
                   help="m/s^3: widen the smoothing window until |jerk| <= J")
    p.add_argument("--speed-limit", type=float, default=None, metavar="V", help="m/s, end-effector speed bound")
    p.add_argument("--actuator-speed", type=float, default=None, metavar="V",
                   help="m/s, carriage speed bound (default: the largest STATUS1 can report)")
    p.add_argument("--plot", default=None, metavar="PNG", help="path, speed, cable and actuator forces")
    p.add_argument("--compare", action="store_true",
                   help="with --to: also bisect the shortest feasible quintic move under the same limits")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=_plan)


def _plan(args: argparse.Namespace) -> int:
    from cableloop.app.analyze import parse_position
    from cableloop.controller.planner import GeometricPath, PlanLimits, load_path, plan, shortest_quintic, write_csv

    rig = compose.load(args.config)
    mech, ctl = rig.mech, rig.cfg.control
    for name in ("margin", "smooth", "jerk", "speed_limit", "actuator_speed"):
        v = getattr(args, name)
        if v is not None and not (math.isfinite(v) and v >= 0):
            raise ConfigError(f"--{name.replace('_', '-')}: expected a non-negative, finite number, got {v}")
    if args.compare and not args.to:
        raise ConfigError("--compare: needs --to (a quintic move has two ends)")
    out = Path(args.out)
    if not out.parent.is_dir():
        raise ConfigError(f"--out {out}: the folder {out.parent} does not exist")
    margin = ctl.tension_margin + HEADROOM if args.margin is None else args.margin
    lim = PlanLimits.from_control(ctl, margin=margin, smooth=args.smooth, jerk=args.jerk,
                                  speed_limit=args.speed_limit, actuator_speed=args.actuator_speed)
    lim.check()
    if args.to:
        path = GeometricPath(np.stack([mech.p_ref, parse_position(args.to, mech.d, option="--to")]))
    else:
        path = load_path(Path(args.path), mech.d)
    t0 = time.perf_counter()
    pl = plan(mech, ctl, path, lim, progress=lambda m: print(f"cableloop plan: {m}", file=sys.stderr)
              if not args.json else None)
    write_csv(pl, out)
    res = {**pl.as_dict(), "margin": lim.margin, "out": str(out), "solve_s": time.perf_counter() - t0}
    if args.compare:
        q = shortest_quintic(mech, ctl, lim, path.points[0], path.points[-1])
        res["quintic_duration"] = q
        res["rigid_over_quintic"] = pl.rigid_duration / q
        res["duration_over_quintic"] = pl.duration / q
    if args.plot:
        from cableloop.controller.plan_plot import plot_plan

        plot_plan(mech, lim, pl, Path(args.plot))
        res["plot"] = args.plot
    parts = ", ".join(f"{b['from_t']:.3f}-{b['to_t']:.3f} s {b['constraint']}" for b in pl.binding)
    text = (f"plan: {pl.length:.4f} m in {pl.duration:.4f} s (rigid optimum {pl.rigid_duration:.4f} s, smoothing "
            f"{pl.smooth:g} s, stretch {pl.stretch:.4f}); min cable force {pl.min_cable_force:.3f} N ({pl.min_cable}), "
            f"max |fm| {pl.max_actuator_force:.2f} N, max speed {pl.max_speed:.3f} m/s; written to {out}\n"
            f"binding: {parts}")
    if args.compare:
        text += (f"\nshortest feasible quintic move: {res['quintic_duration']:.4f} s "
                 f"(plan {res['duration_over_quintic']:.3f}x, rigid optimum {res['rigid_over_quintic']:.3f}x)")
    emit(res, args.json, text)
    return 0
