"""``cableloop run`` (real time, on a bus) and ``cableloop hil`` (with the simulator)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from cableloop.app import compose
from cableloop.errors import ConfigError
from cableloop.hil_sim.faults import FAULT_HELP
from cableloop.jsonio import emit

__all__ = ["configure_run", "configure_hil", "build_trajectory", "parse_can", "trajectory_defaults"]


def _traj_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("trajectory (one of: the paper's sinusoid, --to, --csv)")
    g.add_argument("--direction", choices=("centre", "diagonal"), default=None,
                   help="the paper's sinusoid p = A sin(ωt) e along this direction (default: centre)")
    g.add_argument("--amplitude", type=float, default=None,
                   help="m (default: half the paper's amplitude: planar r/2, spatial a/(2√3))")
    g.add_argument("--omega", type=float, default=None,
                   help="rad/s (default: half the section-5 maximum feasible ω)")
    g.add_argument("--periods", type=int, default=5, help="steady periods between the ramps (default 5)")
    g.add_argument("--ramp-periods", type=int, default=2, help="periods of each amplitude ramp (default 2)")
    g.add_argument("--to", default=None, help="point-to-point move from the reference to X,Y[,Z] (m)")
    g.add_argument("--move-time", type=float, default=2.0, help="s, duration of the --to move")
    g.add_argument("--csv", default=None, help="waypoints file with header t,x,y[,z] (s, m)")


def trajectory_defaults() -> dict[str, Any]:
    """The trajectory options of ``run``/``hil`` with their defaults (as the parser holds them)."""
    p = argparse.ArgumentParser(add_help=False)
    _traj_args(p)
    return vars(p.parse_args([]))


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", help="TOML config file")
    _traj_args(p)
    p.add_argument("--force", action="store_true",
                   help="run a trajectory the pre-flight refuses for a soft limit (feasible frequency, cable-force "
                        "margin, gains); hard limits (workspace, stroke, force, non-finite or unresolved plan) "
                        "always refuse")
    p.add_argument("--duration", type=float, default=None, help="s: then run the plan down to a smooth stop (exit 6)")
    p.add_argument("--can-log", default=None, metavar="FILE", help="write every frame (candump .log)")
    p.add_argument("--plot", default=None, metavar="PNG", help="plot plan, estimate (and truth), tensions")
    p.add_argument("--trace", default=None, metavar="FILE.csv|FILE.mcap",
                   help="every control cycle (full rate) as CSV or MCAP (by suffix): plan, estimate, readings, "
                        "forces, Eq. 10 cable forces (and the plant's truth in hil), on the controller clock")
    p.add_argument("--dry-run", action="store_true", help="pre-flight only: print the report and exit")
    p.add_argument("--json", action="store_true", help="one JSON summary object on stdout at the end")
    p.add_argument("--can-log-max-bytes", type=int, default=0, metavar="N",
                   help="rotate the CAN log at this size (bytes; 0: one file)")
    from cableloop.app.bus_args import add_bus_args
    from cableloop.app.zenoh_args import add_zenoh_args

    add_bus_args(p, can_option=True)
    add_zenoh_args(p)


def configure_run(r: argparse.ArgumentParser) -> None:
    """``cableloop run``."""
    _common(r)
    r.add_argument("--timing-log", default=None, metavar="CSV",
                   help="per cycle: start (CLOCK_MONOTONIC), period, compute and SYNC send times (s)")
    r.set_defaults(func=_run)


def configure_hil(h: argparse.ArgumentParser) -> None:
    """``cableloop hil``."""
    _common(h)
    h.add_argument("--fault", action="append", default=[], metavar="NAME[:KEY=VALUE,...]", help=FAULT_HELP)
    h.add_argument("--plant", metavar="TRUTH.toml", default=None,
                   help="simulate hardware that differs from the config: a TOML whose [mechanism], [spring] "
                        "and [sim] keys override the config's for the plant only (the controller keeps CONFIG)")
    h.add_argument("--node-impl", choices=("python", "c"), default=None,
                   help="the virtual nodes' protocol logic (default: [sim] node_impl): python, or c, the "
                        "firmware's own firmware_iface/c/cl_node.c, built with the C compiler on first use")
    m = h.add_argument_group("Monte Carlo robustness (trials on plants drawn around the config)")
    m.add_argument("--plant-spread", action="append", default=[], metavar="SPEC",
                   help="KEY=P%% (uniform ±P %% about the value) or KEY=LO:HI (uniform, the key's unit), "
                        "comma-separated or repeated; KEY one of end_effector_mass, actuator_mass, preload, "
                        "stiffness, cable_ea, cable_damping, cable_mode_damping, pulley_mass, carriage_friction, "
                        "carriage_viscous; "
                        "or the preset 'lab' (masses ±20 %%, preload ±15 %%, friction 0:2 N). Around --plant "
                        "if given. Exit 5 if any trial e-stopped, 6 if any did not complete")
    m.add_argument("--trials", type=int, default=20, help="number of trials (default 20)")
    m.add_argument("--spread-seed", type=int, default=0, help="seed of the draws (trial i depends on it and i only)")
    m.add_argument("--spread-out", default=None, metavar="DIR",
                   help="write each trial's plant as DIR/trial_NNNN.toml (rerun one with --plant)")
    h.add_argument("--stall", action="append", default=[], metavar="AT:DURATION",
                   help="the controller stalls at simulated time AT (s) for DURATION (s): no SYNC, the "
                        "nodes hold their command (a descheduled PC); repeatable")
    h.add_argument("--late-sync", action="append", default=[], metavar="AT:DELAY",
                   help="the controller loses the CPU for DELAY (s) between its wake-up at simulated "
                        "time AT (s) and sending that cycle's SYNC (the wake is on time, the SYNC late); "
                        "repeatable")
    h.set_defaults(func=_hil)


def check_trace(path: str | None) -> None:
    """``--trace``: a .csv or .mcap in a directory that exists (ConfigError, exit 2, before anything runs)."""
    if path is None:
        return
    p = Path(path)
    if p.suffix.lower() not in (".csv", ".mcap"):
        raise ConfigError(f"--trace {path}: expected a .csv or .mcap file (one row or message per control cycle)")
    if p.suffix.lower() == ".mcap":
        from cableloop.telemetry.recording import need_mcap

        need_mcap()
    if not p.parent.is_dir():
        raise ConfigError(f"--trace {path}: directory {p.parent} does not exist")


def parse_stalls(items: list[str], option: str = "--stall") -> tuple[tuple[float, float], ...]:
    """``--stall AT:DURATION`` (or ``--late-sync AT:DELAY``) values; ConfigError naming the bad one."""
    out = []
    for item in items:
        at, sep, dur = item.partition(":")
        try:
            pair = (float(at), float(dur))
        except ValueError:
            pair = None
        if not sep or pair is None or not (pair[0] >= 0 and pair[1] > 0) or not all(map(math.isfinite, pair)):
            raise ConfigError(f"{option} {item!r}: expected AT:DURATION in s, AT >= 0, DURATION > 0")
        out.append(pair)
    return tuple(out)


def _bus(args: argparse.Namespace):
    from cableloop.app.bus_args import bus_choice

    if args.can_log_max_bytes < 0:
        raise ConfigError(f"--can-log-max-bytes: expected bytes >= 0, got {args.can_log_max_bytes}")
    return bus_choice(args)


def parse_can(text: str | None) -> tuple[str | None, str | None]:
    """``INTERFACE[:CHANNEL]`` as (interface, channel)."""
    if not text:
        return None, None
    iface, _, ch = text.partition(":")
    return iface, (ch or None)


def build_trajectory(rig: compose.Rig, args: argparse.Namespace):
    """The trajectory the options describe (validated; errors name the option)."""
    from cableloop.app.analyze import parse_position
    from cableloop.controller.trajectory import Quintic, Sinusoid, load_waypoints
    from cableloop.mechanism.frequency import default_amplitude, direction_vector, feasible_frequency

    cfg, mech = rig.cfg, rig.mech
    chosen = [x for x in ("to", "csv") if getattr(args, x)] + (["direction"] if args.direction else [])
    if len(chosen) > 1:
        raise ConfigError(f"trajectory: give one of --direction/--to/--csv, got {', '.join('--' + c for c in chosen)}")
    if args.to:
        end = parse_position(args.to, mech.d, option="--to")
        return Quintic(mech.p_ref, end, args.move_time)
    if args.csv:
        return load_waypoints(Path(args.csv), mech.d)
    if args.amplitude is not None and not (math.isfinite(args.amplitude) and args.amplitude > 0):
        raise ConfigError(f"--amplitude: expected a positive, finite amplitude (m), got {args.amplitude}")
    name = args.direction or "centre"
    e = direction_vector(mech, name)
    amp = args.amplitude if args.amplitude is not None else 0.5 * default_amplitude(mech, "centre")
    omega = args.omega
    if omega is None:
        lim = feasible_frequency(mech, e, amp, margin=cfg.control.tension_margin)
        if not math.isfinite(lim.omega_max):
            raise ConfigError("--omega: required (no cable force decreases with ω on this path)")
        omega = 0.5 * lim.omega_max
    return Sinusoid(e, amp, omega, periods=args.periods, ramp_periods=args.ramp_periods)


def _title(rig: compose.Rig, traj: Any, s: dict[str, Any]) -> str:
    """The run's settings and outcome in one line (the plot's title)."""
    from cableloop.controller.trajectory import Quintic, Sinusoid

    c = rig.cfg.control
    if isinstance(traj, Sinusoid):
        what = (f"sinusoid A = {traj.amplitude * 1e3:.0f} mm, ω = {traj.omega:.3g} rad/s along "
                f"{np.round(traj.direction, 3).tolist()}")
    elif isinstance(traj, Quintic):
        what = f"quintic move in {traj.duration:g} s"
    else:
        what = f"waypoints, {traj.duration:g} s"
    tr = s["tracking_rms"].get("truth") or s["tracking_rms"].get("estimate")
    out = (f"{rig.cfg.mechanism.kind} ({rig.cfg.source}): {what}; {c.rate:g} Hz, kp {c.kp:g}, kd {c.kd:g}\n"
           f"tracking RMS {tr * 1e6:.3g} µm" if tr is not None else f"{rig.cfg.mechanism.kind}: {what}")
    if s.get("min_tension") is not None:
        out += f", min true tension {s['min_tension']:.3g} N, slack events {s['slack_events']}"
    if s.get("estop"):
        out += f", e-stop {s['estop']['reason']}"
    return out


def _text(s: dict[str, Any]) -> str:
    tr, rel = s["tracking_rms"], s.get("tracking_rms_rel") or {}
    e = s["estop"]
    lines = [f"cycles {s['cycles']}, e-stop: {e['reason'] + ' (' + e['detail'] + ')' if e else 'none'}"]
    for k in ("estimate", "truth"):
        if tr.get(k) is not None:
            extra = f" ({100 * rel[k]:.3f} % of A)" if rel.get(k) is not None else ""
            lines.append(f"tracking RMS ({k} vs plan): {tr[k] * 1e6:.1f} µm{extra}")
    if s.get("estimator_rms") is not None:
        lines.append(f"estimator RMS {s['estimator_rms'] * 1e6:.2f} µm vs plain FK {s['fk_rms'] * 1e6:.2f} µm")
    if s.get("min_tension") is not None:
        lines.append(f"min cable tension (truth) {s['min_tension']:.3f} N, slack events {s['slack_events']}")
    lines.append(f"period p50/p99/max {s['period_p50_us']:.0f}/{s['period_p99_us']:.0f}/{s['period_max_us']:.0f} µs, "
                 f"compute p99 {s['compute_p99_us']:.0f} µs, deadline misses {s['deadline_misses']}"
                 + (" (lockstep: periods on the simulated clock; compute is wall time)"
                    if s.get("mode") == "lockstep" else ""))
    if s.get("bus_load") is not None:
        lines.append(f"bus load {100 * s['bus_load']:.1f} %, frames rejected {s['frames_rejected']}")
    if s["guard"]["tripped_at"] is not None:
        lines.append(f"tension guard acted at plan t = {s['guard']['tripped_at']:.3f} s"
                     + (" and stopped the run" if s["guard"]["stopped"] else ""))
    return "\n".join(lines)


def _exit_code(s: dict[str, Any]) -> int:
    from cableloop.controller.summary import exit_code

    return exit_code(s)


def _preflight_only(rig: compose.Rig, traj, args: argparse.Namespace) -> int:
    from cableloop.app.checks import checked_preflight
    from cableloop.controller.preflight import require_feasible

    rep = checked_preflight(rig.mech, rig.cfg.control, traj)
    text = "\n".join([f"pre-flight: {'ok' if rep.ok else 'REFUSED'}; min cable force {rep.min_cable_force:.3f} N "
                      f"({rep.min_cable}), max |fm| {rep.max_actuator_force:.2f} N, max |lm| {rep.max_stroke:.4f} m, "
                      f"dominant ω {rep.dominant_omega:.3g} rad/s vs smallest natural ω "
                      + (f"{rep.min_force_omega:.3g} (force mode), " if rep.min_force_omega is not None else "")
                      + f"{rep.min_natural_omega:.3g} (section 6)"
                      + (f", ω_max {rep.omega_max:.4g} rad/s" if rep.omega_max else "")]
                     + [f"  problem: {p}" for p in rep.problems] + [f"  warning: {w}" for w in rep.warnings]
                     + [f"  note: {n}" for n in rep.notes])
    from cableloop.errors import CableloopError

    try:
        require_feasible(rep, args.force)
    except CableloopError as e:  # one JSON object either way: the report with the refusal in it
        emit({**rep.as_dict(), "error": str(e), "exit_code": e.exit_code}, args.json, text)
        print(f"cableloop {args.command}: error: {e}", file=sys.stderr)
        return e.exit_code
    emit(rep.as_dict(), args.json, text)
    return 0


def _max_cycles(rig: compose.Rig, args: argparse.Namespace) -> int | None:
    if args.duration is None:
        return None
    if not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigError(f"--duration: expected a positive, finite number of seconds, got {args.duration}")
    return int(round(args.duration / rig.period))


def _run(args: argparse.Namespace) -> int:
    from cableloop.app.run import run_realtime

    rig = compose.load(args.config)
    cfg = rig.cfg
    check_trace(args.trace)
    traj = build_trajectory(rig, args)
    if args.dry_run:
        from cableloop.app.bus_args import bus_choice
        from cableloop.app.checks import check_bus_timing
        from cableloop.controller.timing import check_rt_config

        check_rt_config(cfg.control)  # what the run would refuse, the dry run refuses too
        timing = check_bus_timing(cfg, rig.mech.n, bus_choice(args))
        if timing.warning:
            print(f"cableloop run: bus timing: {timing.warning}", file=sys.stderr)
        return _preflight_only(rig, traj, args)
    choice = _bus(args)
    from cableloop.app.zenoh_args import apply_overrides

    tel = apply_overrides(cfg.telemetry, args)
    s, ctrl = run_realtime(rig, traj, force=args.force, choice=choice, can_log=args.can_log,
                           can_log_max_bytes=args.can_log_max_bytes,
                           max_cycles=_max_cycles(rig, args), telemetry=tel)
    if args.plot:
        from cableloop.controller.plots import plot_run

        plot_run(ctrl.outcome(), None, Path(args.plot), title=_title(rig, traj, s))
    if args.timing_log:
        ctrl.stats.write_csv(args.timing_log)
    if args.trace:
        from cableloop.controller.trace import write_trace

        s["trace"] = {"file": args.trace, "rows": write_trace(ctrl.rec, args.trace, robot=tel.robot)}
    emit(s, args.json, _text(s))
    if s["estop"]:
        print(f"cableloop run: e-stop: {s['estop']['reason']}: {s['estop']['detail']}", file=sys.stderr)
    return _exit_code(s)


def _hil(args: argparse.Namespace) -> int:
    from cableloop.app.hil import run_hil
    from cableloop.hil_sim.faults import parse_faults

    rig = compose.with_node_impl(compose.load(args.config, args.plant), args.node_impl)
    cfg = rig.cfg
    check_trace(args.trace)
    parse_faults(args.fault)
    stalls = parse_stalls(args.stall)
    late_syncs = parse_stalls(args.late_sync, "--late-sync")
    spread = None
    if args.plant_spread:
        from cableloop.app.spread import check_spread, parse_spread

        spread = parse_spread(args.plant_spread)
        check_spread(rig, spread, args.trials)
        if args.can_log:
            raise ConfigError("--can-log: one log is one run; not with --plant-spread")
    traj = build_trajectory(rig, args)
    if args.dry_run:
        return _preflight_only(rig, traj, args)
    choice = _bus(args)
    from cableloop.app.zenoh_args import apply_overrides

    tel = apply_overrides(cfg.telemetry, args)
    if spread is not None:
        return _spread(rig, traj, spread, args, choice, tel, stalls, late_syncs)
    res = run_hil(rig, traj, force=args.force, faults=tuple(args.fault), choice=choice,
                  can_log_max_bytes=args.can_log_max_bytes,
                  can_log=args.can_log, max_cycles=_max_cycles(rig, args), telemetry=tel, stalls=stalls,
                  late_syncs=late_syncs)
    s = res.summary
    if args.plot:
        from cableloop.controller.plots import plot_run

        plot_run(res.controller.outcome(), res.truth_p, Path(args.plot), title=_title(rig, traj, s))
    if args.trace:
        from cableloop.controller.trace import write_trace

        s["trace"] = {"file": args.trace, "rows": write_trace(res.controller.rec, args.trace, res.truth_p,
                                                                    robot=tel.robot)}
    emit(s, args.json, _text(s))
    if s["estop"]:
        print(f"cableloop hil: e-stop: {s['estop']['reason']}: {s['estop']['detail']}", file=sys.stderr)
    return _exit_code(s)


def _spread(rig: compose.Rig, traj: Any, spread: Any, args: argparse.Namespace, choice: Any, tel: Any,
            stalls: Any, late_syncs: Any) -> int:
    """``hil --plant-spread``: the trials, their distribution, the worst exit code of a trial."""
    from cableloop.app.hil import run_hil
    from cableloop.app.spread import run_spread, stderr_progress, text

    max_cycles = _max_cycles(rig, args)

    def one(trial_rig: compose.Rig) -> dict[str, Any]:
        return run_hil(trial_rig, traj, force=args.force, faults=tuple(args.fault), choice=choice,
                       max_cycles=max_cycles, telemetry=tel, stalls=stalls, late_syncs=late_syncs).summary

    out = run_spread(rig, spread, args.trials, args.spread_seed, one,
                     out_dir=Path(args.spread_out) if args.spread_out else None, progress=stderr_progress)
    if args.plot:
        from cableloop.app.spread_plot import plot_spread

        c = rig.cfg.control
        plot_spread(out, Path(args.plot), f"{rig.cfg.mechanism.kind} ({rig.cfg.source}), {out['trials']} trials, "
                                          f"{c.rate:g} Hz, kp {c.kp:g}, kd {c.kd:g}: plants drawn from "
                                          f"{spread.text}")
    emit(out, args.json, text(out))
    return int(out["exit_code"])
