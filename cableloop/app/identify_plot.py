"""PNG of an identification (``identify --plot``): the measured actuator forces against Eq. 11 with
the identified parameters, per actuator, and the residual's distribution."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cableloop.mechanism.geometry import Mechanism

__all__ = ["plot_fit"]


def plot_fit(mech: Mechanism, t: np.ndarray, lm: np.ndarray, fm: np.ndarray, fit: Any, path: Path,
             title: str, window: int = 41) -> Path:
    """Write the figure (the same smoothing and samples as :func:`fit_parameters`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cableloop.mechanism.identification import REVERSAL_SPEED, regressors, smooth
    from cableloop.mechanism.kinematics import forward_batch, inverse

    dt = float(np.median(np.diff(t)))
    p = forward_batch(mech, lm, np.broadcast_to(mech.p_ref, (len(t), mech.d)))
    f_at = np.vstack([fm[:1], 0.5 * (fm[1:] + fm[:-1])])
    lmd = smooth(lm, dt, window, 1)
    X, names = regressors(mech, smooth(p, dt, window), smooth(p, dt, window, 2), lmd, smooth(lm, dt, window, 2),
                          smooth(inverse(mech, p)[0], dt, window, 2))
    theta = np.array([fit.end_effector_mass if k == "end_effector_mass" else getattr(fit, k)[i] for k, i in names])
    model = (X @ theta).reshape(len(t), mech.n)
    meas = smooth(f_at, dt, window)
    used = np.all(np.abs(lmd) >= REVERSAL_SPEED, axis=1)
    used[:window] = used[-window:] = False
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
