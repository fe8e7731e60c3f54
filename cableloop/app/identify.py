"""``cableloop identify``: measure the prototype's parameters and write a calibrated config.

The experiment (:mod:`controller.excitation`) is pre-flighted like any run, with the cable forces
kept ``EXTRA_MARGIN`` above the margin; it runs on the prototype, on the bus ``run`` would use
(the command line's, else ``[can]``, else python-can's configuration), or with ``--plant`` in the
HIL on that simulated plant. The fit (:mod:`mechanism.identification`)
is least squares on Eq. 11, and per spring sensor a line through its readings against the
deflection the encoders imply; the calibrated config is CONFIG with the identified values (per
actuator and loop) in ``[mechanism]``, ``[spring]``, ``[control]`` (the friction the controller
compensates, the spring sensors' calibration) and ``[sim]`` (so ``hil`` on it simulates the
identified robot). During the experiment the estimator trusts the encoders
(``sigma_delta`` raised to ``SIGMA_DELTA``): an uncalibrated spring sensor can neither bias the
pose nor trip the innovation gate.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from cableloop.app import compose
from cableloop.config import load_config, per_actuator, read_toml
from cableloop.errors import EXIT_GUARD, ConfigError, InfeasibleError
from cableloop.jsonio import emit

__all__ = ["configure", "calibrated_tables", "toml_text"]

PARAMS = ("actuator_mass", "preload", "stiffness", "carriage_friction", "carriage_viscous")
SIGMA_DELTA = 2e-3
"""m, the spring sensors' noise the estimator assumes during the experiment (they are not yet calibrated)"""
AMPLITUDE = 0.5
"""the excitation's largest per-axis amplitude, a fraction of the mechanism's size (r or a);
the pre-flight may take less"""


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", help="TOML config file (the model to start from)")
    p.add_argument("--out", required=True, metavar="CALIBRATED.toml", help="the calibrated config to write")
    p.add_argument("--plant", metavar="TRUTH.toml", default=None,
                   help="identify a simulated plant that differs from CONFIG (HIL; [mechanism], [spring], [sim] "
                        "keys; an empty file: CONFIG's own), instead of the prototype on the bus")
    p.add_argument("--amplitude", type=float, default=None,
                   help=f"m, largest per-axis excursion (default {AMPLITUDE:g} × the mechanism's size; the "
                        "pre-flight may reduce it)")
    p.add_argument("--duration", type=float, default=24.0, help="s, length of the experiment (default 24)")
    p.add_argument("--plot", default=None, metavar="PNG", help="Eq. 11 fit against the measured forces")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    from cableloop.app.bus_args import add_bus_args

    add_bus_args(p, can_option=True)
    p.set_defaults(func=_identify)


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(f"no TOML form for {type(v).__name__}")


def toml_text(tables: dict[str, dict[str, Any]], header: list[str]) -> str:
    """Flat TOML tables (a config's) as text, ``header`` as comments."""
    lines = [f"# {h}" for h in header]
    for name, table in tables.items():
        lines += ["", f"[{name}]"] + [f"{k} = {_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def _num(v: float) -> float:
    return float(f"{v:.6g}")


def _per(v: np.ndarray) -> list[float]:
    return [_num(float(x)) for x in v]


def calibrated_tables(config: Path, fit: Any, sensors: Any = None) -> dict[str, dict[str, Any]]:
    """CONFIG's tables with the identified values (per actuator and loop) in place; ``sensors``:
    the spring sensors' :class:`~cableloop.mechanism.identification.SensorFit` (None: kept)."""
    data = read_toml(config, "config")
    tables: dict[str, dict[str, Any]] = {k: dict(v) for k, v in data.items() if isinstance(v, dict)}
    tables.setdefault("mechanism", {})["end_effector_mass"] = _num(float(fit.end_effector_mass))
    tables["mechanism"]["actuator_mass"] = _per(fit.actuator_mass)
    tables.setdefault("spring", {})["preload"] = _per(fit.preload)
    tables["spring"]["stiffness"] = _per(fit.stiffness)
    for sec in ("control", "sim"):
        tables.setdefault(sec, {})["carriage_friction"] = _per(np.maximum(fit.carriage_friction, 0.0))
        tables[sec]["carriage_viscous"] = _per(np.maximum(fit.carriage_viscous, 0.0))
        if sensors is not None:
            tables[sec]["deflection_offset"] = _per(sensors.offset)
            tables[sec]["deflection_gain"] = _per(sensors.gain)
    return tables


def _experiment_rig(rig: compose.Rig) -> compose.Rig:
    """``rig`` with the estimator trusting the encoders (the spring sensors are being calibrated)."""
    c = rig.cfg.control
    control = dataclasses.replace(c, sigma_delta=max(c.sigma_delta, SIGMA_DELTA))
    return dataclasses.replace(rig, cfg=dataclasses.replace(rig.cfg, control=control))


def _check(args: argparse.Namespace, rig: compose.Rig) -> float:
    if not (math.isfinite(args.duration) and 8.0 <= args.duration <= 600.0):
        raise ConfigError(f"--duration: expected 8 to 600 s, got {args.duration}")
    amp = AMPLITUDE * rig.mech.size if args.amplitude is None else args.amplitude
    if not (math.isfinite(amp) and 0 < amp <= rig.mech.size):
        raise ConfigError(f"--amplitude: expected 0 < A <= {rig.mech.size:g} m (the mechanism's size), got {amp}")
    out = Path(args.out)
    if out.suffix != ".toml":
        raise ConfigError(f"--out: expected a .toml file, got {args.out!r}")
    if not out.parent.exists():
        raise ConfigError(f"--out: directory {str(out.parent)!r} does not exist")
    return amp


def _run(rig: compose.Rig, traj: Any, choice: Any, on_hil: bool) -> tuple[dict[str, Any], Any]:
    """The experiment: HIL (lockstep, a progress bar) or the real bus."""
    if on_hil:
        from tqdm import tqdm

        from cableloop.app.hil import run_hil

        total = int(round(traj.duration / rig.period))
        with tqdm(total=total, desc="identify: experiment", unit="cycle", leave=False, disable=None) as bar:
            def tick(ctrl: Any, _tr: Any) -> None:
                if ctrl.mode.name == "FORCE":
                    bar.update(1)

            res = run_hil(rig, traj, choice=choice if choice.interface else None, on_cycle=tick)
        return res.summary, res.controller
    from cableloop.app.run import run_realtime

    print(f"identify: running the {traj.duration:.0f} s experiment on the bus", file=sys.stderr, flush=True)
    return run_realtime(rig, traj, choice=choice)


def _identify(args: argparse.Namespace) -> int:
    from cableloop.app.bus_args import bus_choice
    from cableloop.controller.excitation import safe_excitation
    from cableloop.mechanism.geometry import Mechanism
    from cableloop.mechanism.identification import design, fit_deflection_sensors, fit_design
    from cableloop.mechanism.modes import rigid_modes

    rig = compose.load(args.config, args.plant)
    amp_max = _check(args, rig)
    choice = bus_choice(args)
    on_hil = args.plant is not None  # else the prototype, on the bus `run` would use
    traj, rep, amp = safe_excitation(rig.mech, rig.cfg.control, amp_max, args.duration)
    s, ctrl = _run(_experiment_rig(rig), traj, choice, on_hil)
    if s["estop"] or not s["completed"]:
        what = f"e-stop {s['estop']['reason']}: {s['estop']['detail']}" if s["estop"] else "stopped before its end"
        print(f"cableloop identify: the experiment did not complete ({what}); nothing written", file=sys.stderr)
        emit({"error": what, "experiment": s}, args.json, "")
        from cableloop.controller.summary import exit_code

        return exit_code(s) or EXIT_GUARD
    r = ctrl.rec
    on = np.asarray(r.force, dtype=bool)
    t, lm, fm = np.asarray(r.t)[on], np.asarray(r.lm)[on], np.asarray(r.fm)[on]
    c = rig.cfg.control
    n = rig.mech.n
    reading = (np.asarray(r.delta)[on] * np.array(per_actuator(c.deflection_gain, n))
               + np.array(per_actuator(c.deflection_offset, n)))  # the sensors' own readings
    try:
        samples = design(rig.mech, t, lm, fm, kc=c.cable_stiffness)
        fit = fit_design(rig.mech, samples)
        sensors = fit_deflection_sensors(rig.mech, lm, reading, rig.period, c.cable_stiffness)
    except ValueError as e:
        raise InfeasibleError(f"identify: the run does not determine the parameters: {e}") from None
    if not (fit.end_effector_mass > 0 and np.all(fit.actuator_mass > 0) and np.all(fit.preload > 0)):
        raise InfeasibleError(f"identify: the fit is not physical (mp {fit.end_effector_mass:.4g} kg, mm "
                              f"{np.round(fit.actuator_mass, 4).tolist()} kg, fo "
                              f"{np.round(fit.preload, 3).tolist()} N): a longer or larger experiment, or check the "
                              "force and encoder scaling")
    tables = calibrated_tables(Path(args.config), fit, sensors)
    header = [f"calibrated by cableloop identify from {args.config}"
              + (f" on the plant {args.plant}" if args.plant else "") + f", {datetime.date.today().isoformat()}",
              f"end_effector_mass {fit.end_effector_mass:.5g} ± {float(fit.std['end_effector_mass']):.2g} kg; "
              "standard errors per actuator / loop:"]
    header += [f"  {k} ± {np.round(fit.std[k], 5).tolist()}" for k in PARAMS]
    header += [f"  deflection_offset ± {np.round(sensors.offset_std, 7).tolist()} m, deflection_gain ± "
               f"{np.round(sensors.gain_std, 5).tolist()}"]
    out = Path(args.out)
    out.write_text(toml_text(tables, header))
    cal = load_config(out)  # what was written is a valid config
    ident = Mechanism.from_sections(cal.mechanism, cal.spring)
    predicted = sorted(float(w) for w in rigid_modes(rig.mech, rig.mech.p_ref).omega)
    identified = sorted(float(w) for w in rigid_modes(ident, ident.p_ref).omega)
    true_min = s.get("min_tension") is not None
    tmin = s["min_tension"] if true_min else s.get("min_predicted_tension")
    result: dict[str, Any] = {"end_effector_mass": fit.end_effector_mass,
                              "end_effector_mass_std": float(fit.std["end_effector_mass"])}
    for k in PARAMS:
        result[k] = getattr(fit, k).tolist()
        result[f"{k}_std"] = fit.std[k].tolist()
    result["deflection_offset"] = sensors.offset.tolist()
    result["deflection_offset_std"] = sensors.offset_std.tolist()
    result["deflection_gain"] = sensors.gain.tolist()
    result["deflection_gain_std"] = sensors.gain_std.tolist()
    result["pulley_mass"] = fit.pulley_mass.tolist()
    result["pulley_mass_std"] = fit.std["pulley_mass"].tolist()
    result["natural_frequencies"] = {
        "measured": identified, "predicted": predicted,
        "basis": "force mode at the reference pose (rad/s): measured = the identified parameters, predicted = "
                 "CONFIG's"}
    result["experiment"] = {"duration": traj.duration, "amplitude": amp, "min_tension": tmin,
                            "min_tension_is": "true (HIL)" if true_min else "predicted (Eq. 10)",
                            "slack_events": s.get("slack_events"), "samples": fit.samples,
                            "residual_rms": fit.residual_rms, "condition": fit.condition,
                            "preflight_min_cable_force": rep.min_cable_force, "on": "hil" if on_hil else "bus"}
    result["out"] = str(out)
    if args.plot:
        from cableloop.app.identify_plot import plot_fit

        plot_fit(rig.mech, samples, fit, Path(args.plot), title=f"identify {args.config}"
                 + (f" on {args.plant}" if args.plant else ""))
    emit(result, args.json, _text(result))
    return 0


def _text(r: dict[str, Any]) -> str:
    e = r["experiment"]
    lines = [f"experiment: {e['duration']:.0f} s, amplitude {1e3 * e['amplitude']:.0f} mm, min tension "
             f"{e['min_tension']:.3f} N ({e['min_tension_is']}), slack events {e['slack_events']}, "
             f"Eq. 11 residual {e['residual_rms']:.3g} N RMS",
             f"end_effector_mass {r['end_effector_mass']:.5g} ± {r['end_effector_mass_std']:.2g} kg"]
    units = {"actuator_mass": "kg", "preload": "N", "stiffness": "N/m", "carriage_friction": "N",
             "carriage_viscous": "N·s/m"}
    for k in PARAMS:
        vals = ", ".join(f"{v:.5g} ± {sd:.2g}" for v, sd in zip(r[k], r[f"{k}_std"]))
        lines.append(f"{k} ({units[k]}): {vals}")
    lines.append("spring sensors: offset (mm) " + ", ".join(
        f"{1e3 * v:.4f} ± {1e3 * sd:.2g}" for v, sd in zip(r["deflection_offset"], r["deflection_offset_std"]))
        + "; gain " + ", ".join(f"{v:.5f} ± {sd:.2g}" for v, sd in zip(r["deflection_gain"],
                                                                        r["deflection_gain_std"])))
    nf = r["natural_frequencies"]
    lines.append(f"force-mode natural frequencies (rad/s): identified {np.round(nf['measured'], 3).tolist()}, "
                 f"config {np.round(nf['predicted'], 3).tolist()}")
    lines.append(f"wrote {r['out']}: review it, then `cableloop run {r['out']} ...`")
    return "\n".join(lines)
