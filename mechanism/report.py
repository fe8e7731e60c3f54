"""The analysis report: natural-frequency maps (Figs. 6, 8), mode shapes
(Fig. 7), the static workspace, ω_max against k·size/fo, and a Markdown table
comparing every closed form of sections 5-6 with the numerical result."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from cableloop.errors import WorkspaceError
from cableloop.mechanism.closed_forms import VERDICTS, fm_max_paper, natural_frequency_reference_paper, omega_max_paper
from cableloop.mechanism.frequency import direction_vector, feasible_frequency
from cableloop.mechanism.geometry import Mechanism
from cableloop.mechanism.modes import frequency_map, natural_modes
from cableloop.mechanism.statics import workspace_grid

__all__ = ["write_report"]



def _g(v: float | np.ndarray) -> str:
    """A per-actuator value as text: one number, or the list."""
    return f"{v:g}" if isinstance(v, float) else "[" + ", ".join(f"{x:g}" for x in v) + "]"

def _cases(mech: Mechanism) -> list[tuple[str, float]]:
    if mech.kind == "planar":
        return [("centre", mech.size), ("diagonal", mech.size)]
    return [("centre", mech.size / np.sqrt(3)), ("diagonal", 0.3 * mech.size)]


def write_report(mech: Mechanism, out: Path, grid: int = 61, source: str = "") -> dict[str, Any]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    figures: list[str] = []
    rows: list[dict[str, Any]] = []
    slices = [0.0] if mech.kind == "planar" else [0.0, 0.2 * mech.size, -0.2 * mech.size]
    ks = np.linspace(-0.9, 2.0, 16)
    steps = 2 * len(slices) + 2 + len(ks) * 2 + 1
    bar = tqdm(total=steps, desc="analysis", unit="step", leave=False)

    # Static workspace and natural-frequency maps per slice.
    for z, model in [(z, m) for z in slices for m in ("paper", "force")]:
        X, Y, om, sh = frequency_map(mech, n=grid, z=z, model=model)
        fig, axes = plt.subplots(1, mech.d, figsize=(4.2 * mech.d, 3.8), constrained_layout=True)
        for i, ax in enumerate(np.atleast_1d(axes)):
            c = ax.contourf(X, Y, om[..., i], levels=20, cmap="viridis")
            fig.colorbar(c, ax=ax, label=f"ω{i + 1} (rad/s)")
            ax.plot(mech.a[:, 0], mech.a[:, 1], "r^", mech.b[:, 0], mech.b[:, 1], "bv")
            ax.set_aspect("equal")
            ax.set_xlabel("x (m)")
            ax.set_ylabel("y (m)")
            ax.set_title(f"natural frequency {i + 1}" + (f", z = {z:+.3g} m" if mech.d == 3 else "")
                         + (" (force mode)" if model == "force" else " (section 6)"), fontsize=9)
        tag = "_force" if model == "force" else ""
        name = f"natural_frequencies{tag}_z{z:+.3f}.png" if mech.d == 3 else f"natural_frequencies{tag}.png"
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        figures.append(name)
        bar.update()

    # Mode shapes (Fig. 7): a segment per mode at each grid point (planar or z = 0 slice).
    X, Y, om, sh = frequency_map(mech, n=max(9, grid // 4), z=0.0)
    fig, axes = plt.subplots(1, 2, figsize=(9, 4.3), constrained_layout=True)
    seg = 0.35 * (X[0, 1] - X[0, 0])
    for i, ax in enumerate(axes):
        ok = ~np.isnan(om[..., i])
        u = sh[..., :2, i][ok]
        ax.plot(X[ok], Y[ok], "k.", ms=2)
        for (x, y), (ux, uy) in zip(np.stack([X[ok], Y[ok]], -1), u):
            ax.plot([x - seg * ux, x + seg * ux], [y - seg * uy, y + seg * uy], "b-", lw=1)
        ax.set_aspect("equal")
        ax.set_title(f"amplitude ratios, mode {i + 1}" + (" (z = 0, x-y part)" if mech.d == 3 else ""))
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    fig.savefig(out / "mode_shapes.png", dpi=110)
    plt.close(fig)
    figures.append("mode_shapes.png")
    bar.update()

    X, Y, ok = workspace_grid(mech, n=grid * 2)
    fig, ax = plt.subplots(figsize=(4.6, 4.3), constrained_layout=True)
    ax.contourf(X, Y, ok.astype(float), levels=[0.5, 1.5], colors=["#9ecae1"])
    ax.contour(X, Y, ok.astype(float), levels=[0.5], colors="k", linewidths=0.8)
    ax.plot(mech.a[:, 0], mech.a[:, 1], "r^", label="A_i")
    ax.plot(mech.b[:, 0], mech.b[:, 1], "bv", label="B_i")
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("static workspace (all cable forces ≥ 0)" + (", z = 0" if mech.d == 3 else ""))
    fig.savefig(out / "workspace.png", dpi=110)
    plt.close(fig)
    figures.append("workspace.png")
    bar.update()

    # ω_max against q = k·size/fo, numerical and closed form.
    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    for direction, amp in _cases(mech):
        num, pap = [], []
        for q in ks:
            m2 = dataclasses.replace(mech, k=q * mech.fo / mech.size)
            try:
                num.append(feasible_frequency(m2, direction_vector(m2, direction), amp).omega_max)
            except ValueError:
                num.append(np.nan)
            pap.append(omega_max_paper(m2, direction, amp) or np.nan)
            bar.update()
        ax.plot(ks, num, "-", label=f"{direction}, numerical")
        ax.plot(ks, pap, "o", mfc="none", label=f"{direction}, paper")
    ax.set_xlabel("k·size/fo")
    ax.set_ylabel("max feasible ω (rad/s)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.savefig(out / "omega_max_vs_stiffness.png", dpi=110)
    plt.close(fig)
    figures.append("omega_max_vs_stiffness.png")

    # Closed forms against numbers.
    for direction, amp in _cases(mech):
        try:
            lim = feasible_frequency(mech, direction_vector(mech, direction), amp)
        except WorkspaceError as e:  # a config whose loops differ: the paper's case may leave its workspace
            why = "not evaluated for this config: " + str(e).removeprefix("--amplitude: ")
            for qty in ("omega_max", "fm_max"):
                rows.append({"quantity": f"{mech.kind} {direction} {qty}", "amplitude": amp, "numerical": None,
                             "paper": None, "rel_diff": None, "verdict": why})
            continue
        for qty, num_q, pap_q in (("omega_max", lim.omega_max, omega_max_paper(mech, direction, amp)),
                              ("fm_max", lim.fm_max, fm_max_paper(mech, direction, amp))):
            rows.append({"quantity": f"{mech.kind} {direction} {qty}", "amplitude": amp,
                         "numerical": num_q, "paper": pap_q,
                         "rel_diff": None if pap_q is None else (pap_q - num_q) / num_q,
                         "verdict": VERDICTS[f"{mech.kind} {direction} {qty}"]})
    ref = natural_modes(mech, mech.p_ref)
    printed = natural_frequency_reference_paper(mech)
    rows.append({"quantity": f"{mech.kind} reference natural frequency", "amplitude": None,
                 "numerical": ref.omega[0], "paper": printed,
                 "rel_diff": (printed - ref.omega[0]) / ref.omega[0],
                 "verdict": VERDICTS[f"{mech.kind} reference natural frequency"]})
    bar.update()
    bar.close()

    lines = [f"# Analysis report: {mech.kind} mechanism", "",
             f"Config: `{source}`. size = {mech.size:g} m, mp = {mech.mp:g} kg, mm = {_g(mech.mm)} kg, "
             f"fo = {_g(mech.fo)} N, k = {_g(mech.k)} N/m.", "",
             "Numerical values evaluate Eqs. 1-11 directly (section 5: minimum over the path of the "
             "ω² bound from Eq. 10; fm from Eq. 11; section 6: eigenvalues of −G/mp).", "",
             "| quantity | amplitude (m) | numerical | paper (as read) | rel. diff | verdict |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        amp_s = "—" if r["amplitude"] is None else f"{r['amplitude']:.4g}"
        pap_s = "—" if r["paper"] is None else f"{r['paper']:.6g}"
        rd = "—" if r["rel_diff"] is None else f"{r['rel_diff']:+.2e}"
        num_s = "—" if r["numerical"] is None else f"{r['numerical']:.6g}"
        lines.append(f"| {r['quantity']} | {amp_s} | {num_s} | {pap_s} | {rd} | {r['verdict']} |")
    lines += ["", f"Natural frequencies at the reference position: "
              f"{', '.join(f'{w:.5g}' for w in ref.omega)} rad/s.", ""]
    lines += [f"![{f}]({f})" for f in figures]
    (out / "report.md").write_text("\n".join(lines) + "\n")
    return {"figures": figures, "rows": rows, "report": str(out / "report.md")}
