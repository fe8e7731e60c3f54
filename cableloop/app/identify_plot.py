"""PNG of an identification (``identify --plot``): the measured actuator forces against Eq. 11 with
the identified parameters, per actuator, and the residual's distribution."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cableloop.mechanism.geometry import Mechanism

__all__ = ["plot_fit"]


def plot_fit(mech: Mechanism, d: Any, fit: Any, path: Path, title: str) -> Path:
    """Write the figure of the fit ``fit`` to the samples ``d`` (:func:`mechanism.identification.design`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    model, meas, used, t = d.X @ fit.theta, d.y, d.use, d.t
    fig, ax = plt.subplots(mech.n + 1, 1, figsize=(10, 2.4 * (mech.n + 1)))
    tt = t - t[0]
    for i in range(mech.n):
        a = ax[i]
        a.plot(tt, meas[:, i], lw=0.8, label="measured fm (smoothed)")
        a.plot(tt, model[:, i], lw=0.8, ls="--", label="Eq. 11, identified")
        a.set_ylabel(f"fm{i + 1} (N)")
        a.legend(fontsize=8, loc="upper right")
    res = (meas - model)[used].ravel()
    ax[-1].hist(res, bins=80, color="C2")
    ax[-1].set_xlabel(f"residual (N), RMS {np.sqrt(np.mean(res ** 2)):.3g} N over the {used.sum()} samples fitted")
    ax[0].set_title(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
