"""``cableloop analyze``: the paper's analyses (sections 5-6) for a config."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from cableloop.app.compose import load
from cableloop.errors import WorkspaceError
from cableloop.jsonio import emit
from cableloop.mechanism.closed_forms import fm_max_paper, omega_max_paper
from cableloop.mechanism.frequency import default_amplitude, direction_vector, feasible_frequency
from cableloop.mechanism.modes import natural_modes

__all__ = ["configure", "parse_position"]


def configure(p: argparse.ArgumentParser) -> None:
    """``cableloop analyze limits | modes | report``."""
    asub = p.add_subparsers(dest="analysis", required=True, metavar="ANALYSIS")

    lim = asub.add_parser("limits", help="section 5: maximum feasible frequency and actuator force")
    lim.add_argument("config", help="TOML config file")
    lim.add_argument("--direction", choices=("centre", "diagonal"), required=True)
    lim.add_argument("--amplitude", type=float, default=None,
                     help="m (default: planar r, spatial centre a/√3; required for spatial diagonal)")
    lim.add_argument("--margin", type=float, default=0.0, help="N, minimum cable force (default 0)")
    lim.add_argument("--json", action="store_true", help="one JSON object on stdout")
    lim.set_defaults(func=_limits)

    mod = asub.add_parser("modes", help="natural frequencies and mode shapes at a pose (force mode and section 6)")
    mod.add_argument("config")
    mod.add_argument("--at", required=True, help="position X,Y[,Z] in m")
    mod.add_argument("--model", choices=("force", "paper"), default="force",
                     help="what `omega`/`shapes` describe: force (the actuators force-controlled, carriages moving "
                          "with the end-effector: what the prototype shows) or paper (section 6); both are printed")
    mod.add_argument("--json", action="store_true")
    mod.set_defaults(func=_modes)

    rep = asub.add_parser("report", help="PNG figures and a Markdown summary of sections 5-6")
    rep.add_argument("config")
    rep.add_argument("--out", required=True, help="output directory")
    rep.add_argument("--grid", type=int, default=61, help="grid points per axis for the maps")
    rep.add_argument("--json", action="store_true", help="print the summary as JSON")
    rep.set_defaults(func=_report)


def parse_position(text: str, d: int, option: str = "--at") -> np.ndarray:
    """``X,Y[,Z]`` (m) of ``option``; WorkspaceError (exit 2) naming the option."""
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError:
        raise WorkspaceError(f"{option}: expected {d} comma-separated numbers (m), got {text!r}") from None
    if len(vals) != d:
        raise WorkspaceError(f"{option}: expected {d} coordinates for this mechanism, got {len(vals)}")
    if not all(np.isfinite(vals)):
        raise WorkspaceError(f"{option}: expected finite coordinates (m), got {text!r}")
    return np.array(vals)


def _limits(args: argparse.Namespace) -> int:
    mech = load(args.config).mech
    e = direction_vector(mech, args.direction)
    amp = args.amplitude if args.amplitude is not None else default_amplitude(mech, args.direction)
    if mech.kind == "spatial" and args.direction == "diagonal" and not amp < mech.size / np.sqrt(3):
        raise WorkspaceError(f"--amplitude: the spatial diagonal case applies for λ = A/a in (0, 1/√3), "
                             f"got A = {amp:g} m (λ = {amp / mech.size:.4g})")
    lim = feasible_frequency(mech, e, amp, margin=args.margin)
    om_p = omega_max_paper(mech, args.direction, amp) if args.margin == 0 else None
    fm_p = fm_max_paper(mech, args.direction, amp) if args.margin == 0 else None
    out = {"omega_max": lim.omega_max, "omega_max_paper": om_p, "fm_max": lim.fm_max,
           "fm_max_paper": fm_p, "amplitude": amp, "direction": list(lim.direction),
           "critical_cable": lim.critical_cable, "critical_s": lim.critical_s}
    fmt = lambda v, u: "—" if v is None else f"{v:.6g} {u}"  # noqa: E731
    text = "\n".join([
        f"{mech.kind} mechanism, {args.direction} direction {np.round(lim.direction, 4).tolist()}, "
        f"amplitude {amp:.6g} m",
        f"{'':24}{'numerical (Eq. 10/11)':>24}{'paper closed form':>22}",
        f"{'max feasible ω':24}{fmt(lim.omega_max, 'rad/s'):>24}{fmt(om_p, 'rad/s'):>22}",
        f"{'max actuator force':24}{fmt(lim.fm_max, 'N'):>24}{fmt(fm_p, 'N'):>22}",
        f"first slack cable: {lim.critical_cable} at sin(ωt) = {lim.critical_s:+.4f}",
    ])
    emit(out, args.json, text)
    return 0


def _modes(args: argparse.Namespace) -> int:
    from cableloop.mechanism.modes import rigid_modes

    mech = load(args.config).mech
    p = parse_position(args.at, mech.d)
    paper, force = natural_modes(mech, p), rigid_modes(mech, p)
    m = force if args.model == "force" else paper
    out = {"position": list(m.position), "model": args.model, "omega": list(m.omega),
           "shapes": [list(s) for s in m.shapes], "omega_force": list(force.omega), "omega_paper": list(paper.omega)}
    lines = [f"natural frequencies at p = {list(m.position)} m"]
    for title, mm in (("force mode (the carriages move with the end-effector: mp E + mm Jlᵀ Jl)", force),
                      ("the paper's section 6 (cable forces held, end-effector mass only)", paper)):
        lines.append(f" {title}:")
        lines += [f"  ω{i + 1} = {w:.6g} rad/s ({w / (2 * np.pi):.4g} Hz), shape {np.round(v, 4).tolist()}"
                  for i, (w, v) in enumerate(zip(mm.omega, mm.shapes))]
    emit(out, args.json, "\n".join(lines))
    return 0


MAP_GRID = 21
"""points per axis of the move-time map at most (one TOPP-RA solve per point)"""


def _move_time_map(rig: Any, out: Path, grid: int) -> dict[str, Any]:
    """The shortest straight move time from the reference over the workspace, added to the report."""
    from tqdm import tqdm

    from cableloop.controller.plan_limits import HEADROOM, PlanLimits
    from cableloop.controller.plan_plot import plot_move_time_map

    n = max(5, min(grid, MAP_GRID))
    lim = PlanLimits.from_control(rig.cfg.control, margin=rig.cfg.control.tension_margin + HEADROOM)
    with tqdm(total=n * n, desc="move-time map", unit="point", leave=False) as bar:
        res = plot_move_time_map(rig.mech, lim, out, n=n, progress=bar.update)
    md = out / "report.md"
    md.write_text(md.read_text() + "\n## Shortest move time\n\nThe rigid time-optimal duration (TOPP-RA, "
                  f"`cableloop plan`) of a straight move from the reference, cable forces ≥ {lim.margin:g} N, "
                  f"|fm| ≤ {lim.force_limit:g} N; a plan adds its smoothing window ({lim.smooth:g} s). "
                  f"{res['points']} points, {res['min_s']:.3g}-{res['max_s']:.3g} s.\n\n"
                  f"![{res['figure']}]({res['figure']})\n")
    return res


def _report(args: argparse.Namespace) -> int:
    from cableloop.mechanism.report import write_report

    rig = load(args.config)
    summary = write_report(rig.mech, Path(args.out), grid=args.grid, source=rig.cfg.source)
    summary["move_time_map"] = _move_time_map(rig, Path(args.out), args.grid)
    summary["figures"].append(summary["move_time_map"]["figure"])
    emit(summary, args.json, f"report written to {args.out}/report.md "
         f"({len(summary['figures'])} figures)")
    return 0
