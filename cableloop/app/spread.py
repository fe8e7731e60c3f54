"""Monte Carlo robustness: HIL trials on plants drawn around the config (``hil --plant-spread``).

Each trial draws the plant's parameters independently and uniformly from the spread (a
relative ``±P %`` about the base value, or an absolute ``LO:HI`` range), gives the sensors a
seed of their own, and runs the same trajectory with the same controller (CONFIG, never the
draw). Trial ``i`` depends on ``(seed, i)`` only, so a trial is reproduced alone, with more
or fewer trials, or from the plant file ``--spread-out`` writes for it (``hil --plant``).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cableloop.app import compose
from cableloop.config import Config, apply_plant
from cableloop.controller.summary import exit_code
from cableloop.errors import EXIT_ESTOP, EXIT_GUARD, ConfigError

__all__ = ["Spread", "SPREAD_KEYS", "PRESETS", "parse_spread", "draw_plant", "plant_toml", "run_spread",
           "aggregate", "MAX_TRIALS", "UNITS"]

SPREAD_KEYS: dict[str, str] = {
    "end_effector_mass": "mechanism",
    "actuator_mass": "mechanism",
    "preload": "spring",
    "stiffness": "spring",
    "cable_ea": "sim",
    "cable_damping": "sim",
    "cable_mode_damping": "sim",
    "pulley_mass": "sim",
    "carriage_friction": "sim",
    "carriage_viscous": "sim",
}
"""the plant parameters a spread may draw, and their config section"""

UNITS: dict[str, str] = {"end_effector_mass": "kg", "actuator_mass": "kg", "preload": "N", "stiffness": "N/m",
                         "cable_ea": "N", "cable_damping": "", "cable_mode_damping": "",
                         "pulley_mass": "kg", "carriage_friction": "N",
                         "carriage_viscous": "N·s/m"}

PRESETS: dict[str, str] = {
    "lab": "end_effector_mass=20%,actuator_mass=20%,preload=15%,carriage_friction=0:2",
}
"""named spreads: ``lab`` is a new build's usual uncertainty (masses ±20 %, preload ±15 %,
0-2 N Coulomb friction per carriage)"""

MAX_TRIALS = 10_000


@dataclass(frozen=True, slots=True)
class Range:
    """One parameter's draw: uniform on ``[lo, hi]`` (absolute) or on ``base·(1 ± rel)``."""

    key: str
    lo: float
    hi: float
    relative: bool

    def bounds(self, base: float) -> tuple[float, float]:
        """The absolute interval about ``base`` (the config's value)."""
        return (base * (1 - self.lo), base * (1 + self.hi)) if self.relative else (self.lo, self.hi)

    def text(self) -> str:
        return f"±{100 * self.hi:g} %" if self.relative else f"{self.lo:g}:{self.hi:g}"


@dataclass(frozen=True)
class Spread:
    """A parsed ``--plant-spread``."""

    ranges: tuple[Range, ...]
    text: str


def _number(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ConfigError(f"{what}: expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise ConfigError(f"{what}: expected a finite number, got {text!r}")
    return v


def parse_spread(items: list[str]) -> Spread:
    """``KEY=P%`` or ``KEY=LO:HI`` items, comma-separated or repeated, or a preset name
    (:data:`PRESETS`); ConfigError (exit 2) names the item."""
    parts: list[str] = []
    for item in items:
        for piece in item.split(","):
            piece = piece.strip()
            if piece:
                parts.extend(PRESETS[piece].split(",") if piece in PRESETS else [piece])
    if not parts:
        raise ConfigError("--plant-spread: expected KEY=P% or KEY=LO:HI items (or a preset: "
                          f"{', '.join(PRESETS)})")
    ranges: dict[str, Range] = {}
    for piece in parts:
        key, eq, value = piece.partition("=")
        key = key.strip()
        what = f"--plant-spread {piece!r}"
        if not eq:
            raise ConfigError(f"{what}: expected KEY=P% or KEY=LO:HI (or a preset: {', '.join(PRESETS)})")
        if key not in SPREAD_KEYS:
            raise ConfigError(f"{what}: unknown key {key!r}; one of {', '.join(SPREAD_KEYS)}")
        value = value.strip()
        if value.endswith("%"):
            p = _number(value[:-1], what) / 100
            if not 0 <= p < 1:
                raise ConfigError(f"{what}: a relative spread is 0 <= P < 100 %, got {value}")
            ranges[key] = Range(key, p, p, True)
        else:
            lo_s, colon, hi_s = value.partition(":")
            if not colon:
                raise ConfigError(f"{what}: expected P% (relative) or LO:HI (absolute, the key's unit)")
            lo, hi = _number(lo_s, what), _number(hi_s, what)
            if lo > hi:
                raise ConfigError(f"{what}: LO {lo:g} > HI {hi:g}")
            ranges[key] = Range(key, lo, hi, False)
    return Spread(tuple(ranges.values()), ",".join(parts))


def _base(cfg: Config, key: str) -> float:
    """The config's value of ``key`` (per-actuator values: their mean; a draw is common to every actuator)."""
    v = getattr(getattr(cfg, SPREAD_KEYS[key]), key)
    if v is None:
        raise ConfigError(f"--plant-spread {key}: {SPREAD_KEYS[key]}.{key} is unset in the config, nothing to "
                          "spread around (give it, or spread another key)")
    return float(np.mean(v))


def draw_plant(base: Config, spread: Spread, seed: int, trial: int) -> dict[str, dict[str, Any]]:
    """Trial ``trial``'s plant tables (as a plant file holds them): every range drawn uniformly
    from a generator seeded by ``(seed, trial)``, and the sensor noise seed of the trial."""
    rng = np.random.default_rng([seed, trial])
    data: dict[str, dict[str, Any]] = {"sim": {"seed": int(rng.integers(0, 2 ** 31 - 1))}}
    for r in spread.ranges:
        lo, hi = r.bounds(_base(base, r.key))
        data.setdefault(SPREAD_KEYS[r.key], {})[r.key] = float(rng.uniform(lo, hi))
    fc = data.get("sim", {}).get("carriage_friction")
    if fc is not None and base.sim.carriage_breakaway is not None:  # the breakaway keeps its ratio to Coulomb
        fc0 = _base(base, "carriage_friction")
        data["sim"]["carriage_breakaway"] = fc * float(np.mean(base.sim.carriage_breakaway)) / fc0 if fc0 > 0 else fc
    return data


def plant_toml(data: dict[str, dict[str, Any]], comment: str) -> str:
    """``data`` as a plant file (``hil --plant``)."""
    lines = [f"# {comment}"]
    for section in ("mechanism", "spring", "sim"):
        if section in data:
            lines += ["", f"[{section}]"] + [f"{k} = {v!r}" for k, v in data[section].items()]
    return "\n".join(lines) + "\n"


def check_spread(rig: compose.Rig, spread: Spread, trials: int) -> None:
    """Refuse (ConfigError, before anything moves) a trial count out of range, or a spread whose
    corners are not a valid plant."""
    if not 1 <= trials <= MAX_TRIALS:
        raise ConfigError(f"--trials: expected 1 to {MAX_TRIALS}, got {trials}")
    base = rig.plant or rig.cfg
    for corner in (0, 1):
        data: dict[str, dict[str, Any]] = {}
        for r in spread.ranges:
            data.setdefault(SPREAD_KEYS[r.key], {})[r.key] = r.bounds(_base(base, r.key))[corner]
        try:
            compose.with_plant(rig, apply_plant(base, data, "plant"), "plant")
        except ConfigError as e:
            raise ConfigError(f"--plant-spread {spread.text!r}: at its {('lower', 'upper')[corner]} end: {e}") from None


def _pct(values: list[float], q: float) -> float | None:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return float(np.percentile(v, q)) if v else None


def aggregate(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The distribution over trials: tracking (truth vs plan RMS, m and fraction of A),
    minimum true cable tension (N), slack, e-stops, incomplete runs."""
    trk = [r["tracking_rms"] for r in runs]
    rel = [r["tracking_rms_rel"] for r in runs]
    ten = [r["min_tension"] for r in runs]
    worst = max(range(len(runs)), key=lambda i: (runs[i]["exit_code"] != 0, runs[i]["slack_events"],
                                                 trk[i] if trk[i] is not None else math.inf))
    return {
        "trials": len(runs),
        "tracking_rms": {"p50": _pct(trk, 50), "p90": _pct(trk, 90), "max": _pct(trk, 100)},
        "tracking_rms_rel": {"p50": _pct(rel, 50), "p90": _pct(rel, 90), "max": _pct(rel, 100)},
        "min_tension": {"min": _pct(ten, 0), "p10": _pct(ten, 10), "p50": _pct(ten, 50)},
        "slack_trials": sum(1 for r in runs if r["slack_events"]),
        "estop_trials": sum(1 for r in runs if r["estop"]),
        "incomplete_trials": sum(1 for r in runs if r["exit_code"] == EXIT_GUARD),
        "worst_trial": runs[worst]["trial"],
        "exit_code": max((r["exit_code"] for r in runs), key=lambda c: (c == EXIT_ESTOP, c == EXIT_GUARD)),
    }


def run_spread(rig: compose.Rig, spread: Spread, trials: int, seed: int,
               run: Callable[[compose.Rig], dict[str, Any]], out_dir: Path | None = None,
               progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """``trials`` HIL runs (``run(rig)`` → a run summary) on plants drawn by :func:`draw_plant`
    around the rig's plant (its ``--plant`` file, else CONFIG); the summary of :func:`aggregate`
    with the spread, the seed and one row a trial (``runs``). ``spread`` and ``trials`` as
    :func:`check_spread` accepts them."""
    base = rig.plant or rig.cfg
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    runs: list[dict[str, Any]] = []
    for i in range(trials):
        data = draw_plant(base, spread, seed, i)
        label = f"trial {i} of --plant-spread {spread.text!r} --spread-seed {seed}"
        s = run(compose.with_plant(rig, apply_plant(base, data, label), label))
        rel = (s.get("tracking_rms_rel") or {}).get("truth")
        row = {"trial": i, "plant": {k: v for sec in data.values() for k, v in sec.items()},
               "tracking_rms": s["tracking_rms"].get("truth"), "tracking_rms_rel": rel,
               "min_tension": s.get("min_tension"), "slack_events": int(s.get("slack_events") or 0),
               "estop": s["estop"]["reason"] if s["estop"] else None, "completed": bool(s["completed"]),
               "exit_code": exit_code(s)}
        if out_dir is not None:
            path = out_dir / f"trial_{i:04d}.toml"
            path.write_text(plant_toml(data, f"cableloop hil --plant-spread {spread.text!r} --spread-seed {seed}: "
                                             f"trial {i}"))
            row["plant_file"] = str(path)
        runs.append(row)
        if progress is not None:
            trk = f"{100 * rel:.3f} % of A" if rel is not None else (
                f"{1e6 * row['tracking_rms']:.1f} µm" if row["tracking_rms"] is not None else "n/a")
            ten = f"{row['min_tension']:.3f} N" if row["min_tension"] is not None else "n/a"
            progress(f"trial {i + 1}/{trials}: tracking {trk}, min tension {ten}, slack events "
                     f"{row['slack_events']}" + (f", e-stop {row['estop']}" if row["estop"] else ""))
    out = aggregate(runs)
    bounds = {r.key: r.bounds(_base(base, r.key)) for r in spread.ranges}
    out["spread"] = {r.key: {"lo": bounds[r.key][0], "hi": bounds[r.key][1], "as_given": r.text()}
                     for r in spread.ranges}
    out["spread_seed"] = seed
    out["runs"] = runs
    return out


def text(out: dict[str, Any]) -> str:
    """The summary for people."""
    def f(v: float | None, scale: float, unit: str, fmt: str = ".3g") -> str:
        return "n/a" if v is None else f"{v * scale:{fmt}} {unit}"

    t, r, m = out["tracking_rms"], out["tracking_rms_rel"], out["min_tension"]
    lines = [f"{out['trials']} trials, plants drawn from " + ", ".join(
        f"{k} {v['lo']:.4g}..{v['hi']:.4g}" for k, v in out["spread"].items()) + f" (seed {out['spread_seed']})"]
    if r["p50"] is not None:
        lines.append(f"tracking (truth vs plan RMS): p50 {f(r['p50'], 100, '%')}, p90 {f(r['p90'], 100, '%')}, "
                     f"max {f(r['max'], 100, '%')} of A")
    else:
        lines.append(f"tracking (truth vs plan RMS): p50 {f(t['p50'], 1e6, 'µm')}, p90 {f(t['p90'], 1e6, 'µm')}, "
                     f"max {f(t['max'], 1e6, 'µm')}")
    lines.append(f"min true cable tension: min {f(m['min'], 1, 'N', '.3f')}, p10 {f(m['p10'], 1, 'N', '.3f')}, "
                 f"p50 {f(m['p50'], 1, 'N', '.3f')}")
    lines.append(f"trials with slack {out['slack_trials']}, e-stops {out['estop_trials']}, "
                 f"incomplete {out['incomplete_trials']}; worst trial {out['worst_trial']}")
    return "\n".join(lines)


def stderr_progress(line: str) -> None:
    print(line, file=sys.stderr, flush=True)
