"""Reference pages generated from their one source: the config's field specs and the
paper's checked closed forms (``mechanism.closed_forms.VERDICTS``).

``python -m cableloop.app.docs [--check]`` writes (or checks) ``docs/config.md`` and
``docs/paper.md``; a test fails when either is out of date.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from cableloop import config as C
from cableloop.mechanism.closed_forms import VERDICTS

__all__ = ["config_reference", "paper_findings", "PAGES", "main"]

_KIND = {"float": "number", "int": "integer", "bool": "bool", "str": "string", "points": "list of points",
         "ints": "list of integers", "floats": "list of numbers", "strs": "list of strings",
         "per_actuator": "number or list (per actuator)"}


def _default(f: dataclasses.Field) -> str:
    if f.default is not dataclasses.MISSING:
        v = f.default
    elif f.default_factory is not dataclasses.MISSING:
        v = f.default_factory()
    else:
        return "**required**"
    if v is None:
        return "unset"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'`"{v}"`'
    if isinstance(v, tuple):
        return "`[]`" if not v else f"`{list(v)}`"
    return f"`{v:g}`" if isinstance(v, float) else f"`{v}`"


def config_reference() -> str:
    """Every section and key of the TOML config: type, default, meaning (from the field specs)."""
    out = ["# Config reference", "",
           "Generated from the field specs in `cableloop/config.py` (`python -m cableloop.app.docs`).",
           "Units are SI unless a key says otherwise. Unknown keys, wrong types and out-of-range values",
           "stop every command with exit 2, naming the key.", ""]
    for name, (cls, required) in C._SECTIONS.items():
        out += [f"## [{name}]{' (required)' if required else ''}", "", (cls.__doc__ or "").strip(), "",
                "| key | type | default | meaning |", "|---|---|---|---|"]
        for f in dataclasses.fields(cls):
            meta = f.metadata
            kind = _KIND.get(meta.get("kind", ""), meta.get("kind", ""))
            if meta.get("choices"):
                kind = " \\| ".join(f'`"{c}"`' for c in meta["choices"])
            doc = (meta.get("doc") or "").replace("|", "\\|")
            out.append(f"| `{f.name}` | {kind} | {_default(f)} | {doc} |")
        out.append("")
    return "\n".join(out).rstrip() + "\n"


def paper_findings() -> str:
    """The paper's closed forms against a numerical evaluation of its Eqs. 1-11."""
    out = ["# The paper, checked", "",
           'The paper: "Dynamic analysis and natural frequencies of planar and spatial spring-loaded',
           'cable-loop-driven parallel mechanisms". Its Eqs. 1-11 are the model (`mechanism/`); the closed',
           "forms of its sections 5 and 6 are claims, each evaluated against the model in",
           "`tests/mechanism/test_closed_forms.py` (several parameter sets, k = 0, k > 0, k < 0) and",
           "`tests/mechanism/test_statics.py`. The printed text is garbled in places (radicals, fractions,",
           "sub- and superscripts): where a reading of a formula agrees with the model it is given.",
           "Generated from `mechanism/closed_forms.VERDICTS` (`python -m cableloop.app.docs`).", "",
           "| closed form | verdict |", "|---|---|"]
    for k, v in VERDICTS.items():
        out.append(f"| {k} | {'**' + v + '**' if v.startswith(('DISAGREES', 'FALSE')) else v} |")
    out += ["", "Reading of Eq. 13: the printed `Mp p̈ + G ṗ = 0` is taken as `Mp p̈ − G p = 0`, so",
            "ω² = eig(−G)/mp (`mechanism.modes.natural_modes`). These are the paper's section-6 frequencies",
            "(cable forces held, end-effector mass only). Under force commands the carriages move with the",
            "end-effector (mass `mp I + mm Jlᵀ Jl`): `mechanism.modes.rigid_modes` gives those modes, the",
            "ones the simulated plant (and a prototype under force control) oscillates at. `cableloop analyze",
            "modes` prints both; its `omega` is the force-mode one unless `--model paper` (`omega_force`,",
            "`omega_paper` in `--json` either way). At the reference `Jlᵀ Jl = E` for both mechanisms, so",
            "there ω_force = ω_paper·√(mp/(mp + mm)): 0.58× with the planar config's masses. `analyze",
            "report` draws both maps (`natural_frequencies*.png`, `natural_frequencies_force*.png`).", "",
            "## Geometry the text implies (its figures are missing)", "",
            "- Planar (Fig. 3): four pulleys at the corners of a square of side 2r about the origin; loop i",
            "  runs from the end-effector to two opposite corners A_i, B_i (loop 1 on one diagonal, loop 2 on",
            "  the other). Centre-line directions join midpoints of opposite sides; diagonals are diagonals.",
            "- Spatial (Fig. 4): six pulleys at ±a on each axis (a regular octahedron); loop i uses the two",
            "  vertices on axis i. Diagonal directions are the axes, centre-line directions (±1, ±1, ±1)/√3.",
            "- Symbols: mp end-effector mass, mm each actuator's mass, fo spring preload, k spring stiffness",
            "  (zero or negative allowed), fa, fb cable forces of a loop's two sides, fs spring forces, fm",
            "  actuator forces, lm actuator displacements, δ spring deformations, Sa, Sb unit vectors from",
            "  the end-effector towards the pulleys A_i, B_i."]
    return "\n".join(out) + "\n"


PAGES = {"docs/config.md": config_reference, "docs/paper.md": paper_findings}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cableloop.app.docs", description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=".", help="the repository (default: here)")
    ap.add_argument("--check", action="store_true", help="exit 1 if a page differs from what it would be")
    a = ap.parse_args(argv)
    stale = []
    for rel, make in PAGES.items():
        path = Path(a.root) / rel
        text = make()
        if a.check:
            if not path.exists() or path.read_text() != text:
                stale.append(rel)
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
    if stale:
        print(f"out of date: {', '.join(stale)} (run: python -m cableloop.app.docs)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
