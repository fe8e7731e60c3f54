"""PNG of a Monte Carlo spread (``hil --plant-spread --plot``): the distributions of tracking and
minimum true cable tension over the trials, and tracking against each drawn parameter."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cableloop.app.spread import UNITS

__all__ = ["plot_spread"]


def plot_spread(out: dict[str, Any], path: Path, title: str) -> Path:
    """Write the figure of ``out`` (:func:`cableloop.app.spread.run_spread`'s summary)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = out["runs"]
    rel = all(r["tracking_rms_rel"] is not None for r in runs)
    trk = np.array([(100 * r["tracking_rms_rel"]) if rel else 1e6 * (r["tracking_rms"] or np.nan) for r in runs])
    unit = "% of A" if rel else "µm"
    ten = np.array([r["min_tension"] if r["min_tension"] is not None else np.nan for r in runs])
    bad = np.array([bool(r["slack_events"] or r["exit_code"]) for r in runs])
    keys = list(out["spread"])
    ncol = max(2, len(keys))
    fig, ax = plt.subplots(2, ncol, figsize=(3.6 * ncol, 6.4), squeeze=False)
    ax[0, 0].hist(trk[np.isfinite(trk)], bins=max(5, len(runs) // 4), color="C0")
    ax[0, 0].set_xlabel(f"tracking RMS, truth vs plan ({unit})")
    ax[0, 0].set_ylabel("trials")
    ax[0, 1].hist(ten[np.isfinite(ten)], bins=max(5, len(runs) // 4), color="C2")
    ax[0, 1].set_xlabel("min true cable tension (N)")
    for a in ax[0, 2:]:
        a.axis("off")
    for j, key in enumerate(keys):
        a = ax[1, j]
        x = np.array([r["plant"][key] for r in runs])
        a.scatter(x[~bad], trk[~bad], s=12, color="C0", label="clean")
        if bad.any():
            a.scatter(x[bad], trk[bad], s=16, color="C3", marker="x", label="slack or stop")
        a.set_xlabel(f"{key} ({UNITS[key]})" if UNITS.get(key) else key)
        a.set_ylabel(f"tracking ({unit})")
        lo, hi = out["spread"][key]["lo"], out["spread"][key]["hi"]
        a.axvspan(lo, hi, color="0.92", zorder=0)
    ax[1, 0].legend(fontsize=8)
    for a in ax[1, len(keys):]:
        a.axis("off")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
