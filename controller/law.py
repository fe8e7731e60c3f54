"""The control law of one cycle, compiled (numba): Eq. 11 feedforward + feedback.

    p1, v1 = state predicted at the next SYNC under the forces applied now (+ b̂)
    a_cmd  = p̈_d + kp (p_d - p1) + kd (ṗ_d - v1) - b̂
    fm     = fm_ff(plan, mid-interval) + Bm (kp e + kd ė - b̂)  (Eq. 11; Bm = ∂fm/∂p̈)
             + friction(plan's carriage speeds, mid-interval)
    fa, fb = Eq. 10 at (p1, a_cmd): the tensions this command is predicted to produce

The correction ``c = kp e + kd ė - b̂`` is shaped between cycles (:class:`CorrectionShaping`),
and Eq. 10 is predicted at the shaped correction:

- a notch at the cable mode (``[control] cable_notch_width``; the mode from ``cable_stiffness``,
  :func:`mechanism.cable_mode.cable_mode`): the feedback has gain at the lightly damped
  end-effector-on-cable mode, and with a sensor that reports a few cycles late its phase turns
  from damping that mode to driving it (a 2-cycle latency: an 81 Hz force oscillation of ±2 N
  and cables slack hundreds of times). Without gain there the delay cannot drive it;
- then a step limit: ``Bm c`` may change by at most ``step`` newtons (on the actuator that
  changes most) from the last cycle's, the whole change scaled down as one (its direction
  kept). A step in the actuator forces rings the same mode, which slackens a cable that Eq. 10
  predicts taut: after a stall of the loop (the nodes hold the last forces), a burst of late
  feedback or any jump of the estimate the error is corrected over a few cycles, not in one.

``b̂`` is the estimator's disturbance estimate (m/s², :func:`controller.estimator.ekf_step_kernel`):
the acceleration the model leaves unexplained, cancelled through ``Bm`` like the error terms.
The plan enters time-scaled by the tension guard (``τ̇ = s``): ṗ = p'(τ) s,
p̈ = p''(τ) s² + p'(τ) ṡ. Same arithmetic as the reference functions of
:mod:`mechanism.dynamics`; ``tests/controller/test_law.py`` checks it there.
"""

from __future__ import annotations

import numpy as np

from cableloop._jit import njit
from cableloop.controller.estimator import EkfStep, ekf_step_kernel
from cableloop.controller.shaping import CorrectionShaping
from cableloop.mechanism.fast import PointModel, k_forward_accel, k_friction, k_mv, k_terms

__all__ = ["control_law", "ekf_and_law", "CorrectionShaping"]


@njit(cache=True)
def _law(A, B, la0, lb0, mp, mm, fo, k, p_hat, v_hat, fm_now, T, r_p, r_v, r_a, m_p, m_v, m_a, s, sdot,
         kp, kd, bias, fr, shape, hist, hist_out):
    """``shape`` = [b0, b1, b2, a1, a2, step] (the notch's biquad, the step limit, N); ``hist`` (5, d):
    the notch's last two inputs and outputs and the last shaped correction (row 0 NaN: none yet),
    read only; this cycle's into ``hist_out``."""
    a_now = k_forward_accel(A, B, la0, lb0, mp, mm, fo, k, p_hat, v_hat, fm_now - k_friction(A, B, p_hat, v_hat, fr),
                            np.zeros(p_hat.shape[0])) + bias
    p1 = p_hat + v_hat * T + 0.5 * a_now * T * T
    v1 = v_hat + a_now * T
    v_d = r_v * s
    a_d = r_a * s * s + r_v * sdot
    corr = kp * (r_p - p1) + kd * (v_d - v1) - bias
    fm_ff, _, _, Bm, _, _, _ = k_terms(A, B, la0, lb0, mp, mm, fo, k, m_p, m_v * s, m_a * s * s + m_v * sdot)
    d = corr.shape[0]
    fresh = hist[0, 0] != hist[0, 0]  # NaN: the first shaped cycle starts at rest at this correction
    for j in range(d):
        x1, x2, y1, y2 = (corr[j], corr[j], corr[j], corr[j]) if fresh else (hist[0, j], hist[1, j], hist[2, j],
                                                                            hist[3, j])
        y = shape[0] * corr[j] + shape[1] * x1 + shape[2] * x2 - shape[3] * y1 - shape[4] * y2
        hist_out[0, j], hist_out[1, j], hist_out[2, j], hist_out[3, j] = corr[j], x1, y, y1
        corr[j] = y
    step = shape[5]
    if step < np.inf:  # the change of Bm c since the last cycle (the first: from none), at most step N
        prev = np.zeros(d)
        if not fresh:
            for j in range(d):
                prev[j] = hist[4, j]
        big = 0.0
        for i in range(Bm.shape[0]):
            dF = 0.0
            for j in range(d):
                dF += Bm[i, j] * (corr[j] - prev[j])
            big = max(big, abs(dF))
        if big > step:
            f = step / big
            for j in range(d):
                corr[j] = prev[j] + f * (corr[j] - prev[j])
    for j in range(d):
        hist_out[4, j] = corr[j]
    fm = fm_ff + k_mv(Bm, corr) + k_friction(A, B, m_p, m_v * s, fr)
    _, fa, fb, _, _, _, _ = k_terms(A, B, la0, lb0, mp, mm, fo, k, p1, v1, a_d + corr)
    return fm, fa, fb


def control_law(model: PointModel, p_hat: np.ndarray, v_hat: np.ndarray, fm_now: np.ndarray, T: float,
                ref: tuple[np.ndarray, np.ndarray, np.ndarray], mid: tuple[np.ndarray, np.ndarray, np.ndarray],
                s: float, sdot: float, kp: float, kd: float, bias: np.ndarray | None = None,
                friction: np.ndarray | None = None, shaping: CorrectionShaping | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(fm, fa, fb) for this cycle; ``ref`` = plan (p, p', p'') at the next SYNC, ``mid`` at
    the middle of the period the force will be held (zero-order hold); ``bias``: b̂ (m/s²,
    default none); ``friction``: the carriages' [Coulomb N, viscous N·s/m], (2,) or (2, n) per carriage
    (default none); ``shaping``: the correction's notch and step limit (default none)."""
    d = p_hat.shape[0]
    b = np.zeros(d) if bias is None else np.asarray(bias, dtype=float)
    n = model.mech.n
    fr = np.zeros((2, n)) if friction is None else np.asarray(friction, dtype=float)
    if fr.ndim == 1:
        fr = np.ascontiguousarray(np.repeat(fr[:, None], n, axis=1))
    sh = CorrectionShaping.make(d) if shaping is None else shaping
    return _law(*model.geometry, *model.params, p_hat, v_hat, fm_now, float(T), ref[0], ref[1], ref[2], mid[0], mid[1],
                mid[2], float(s), float(sdot), float(kp), float(kd), b, fr, sh.shape, sh.hist, sh.out)


@njit(cache=True)
def _ekf_law(A, B, la0, lb0, mp, mm, fo, k, x, P, predict, dt, q, fm_prev, z, valid, r, kc, gate, out, bias,
             bias_gain, fr, fm_now, T, r_p, r_v, r_a, m_p, m_v, m_a, s, sdot, kp, kd, shape, hist, hist_out):
    """The cycle's two kernels in one call: the EKF step (``estimator.ekf_step_kernel``, in
    place on ``x``, ``P``), then :func:`_law` at the new estimate; also returns that
    estimate ``p̂, v̂`` (fresh arrays); the law uses the updated disturbance estimate."""
    ekf_step_kernel(A, B, la0, lb0, mp, mm, fo, k, x, P, predict, dt, q, fm_prev, z, valid, r, kc, gate, out, bias,
                    bias_gain, fr)
    d = x.shape[0] // 2
    p_hat, v_hat = x[:d].copy(), x[d:].copy()
    fm, fa, fb = _law(A, B, la0, lb0, mp, mm, fo, k, p_hat, v_hat, fm_now, T, r_p, r_v, r_a, m_p, m_v, m_a, s,
                      sdot, kp, kd, bias[:d], fr, shape, hist, hist_out)
    return fm, fa, fb, p_hat, v_hat


def ekf_and_law(model: PointModel, ekf_args: EkfStep, fm_now: np.ndarray, T: float,
                ref: tuple[np.ndarray, np.ndarray, np.ndarray], mid: tuple[np.ndarray, np.ndarray, np.ndarray],
                s: float, sdot: float, kp: float, kd: float, shaping: CorrectionShaping | None = None
                ) -> tuple[np.ndarray, ...]:
    """EKF update (``ekf_args`` from ``CableEKF.kernel_update``) and :func:`control_law` at the
    updated estimate, in one compiled call (the per-cycle path of the compiled backend):
    ``(fm, fa, fb, p̂, v̂)``; ``shaping`` as there (default none)."""
    sh = CorrectionShaping.make(model.mech.d) if shaping is None else shaping
    return _ekf_law(*model.geometry, *model.params, *ekf_args, fm_now, float(T), ref[0], ref[1], ref[2], mid[0], mid[1],
                    mid[2], float(s), float(sdot), float(kp), float(kd), sh.shape, sh.hist, sh.out)
