"""The end-of-run summary (the ``--json`` object of ``cableloop run`` / ``hil``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from cableloop.controller.loop import RunOutcome
from cableloop.mechanism.kinematics import forward_batch

__all__ = ["summarise", "SUMMARY_KEYS", "exit_code"]

SUMMARY_KEYS = ("tracking_rms", "tracking_max", "estimator_rms", "fk_rms", "min_tension", "slack_events",
                "deadline_misses", "cycles", "period_p50_us", "period_p99_us", "period_max_us", "compute_p99_us",
                "bus_load", "estop", "frames_rejected")


def _rms(e: np.ndarray) -> float:
    """RMS of the Euclidean norm over rows (rows with NaN, e.g. missing feedback, skipped)."""
    e = e[np.all(np.isfinite(e), axis=-1)] if e.size else e
    return float(np.sqrt(np.mean(np.sum(e * e, axis=-1)))) if e.size else float("nan")


def _max(e: np.ndarray) -> float:
    e = e[np.all(np.isfinite(e), axis=-1)] if e.size else e
    return float(np.max(np.linalg.norm(e, axis=-1))) if e.size else float("nan")


def summarise(run: RunOutcome, truth_p: np.ndarray | None = None, min_tension: float | None = None,
              slack_events: int | None = None, bus_bits: int = 0, elapsed: float = 0.0,
              bitrate: int = 1_000_000, amplitude: float | None = None) -> dict[str, Any]:
    """Errors in m (Euclidean norm of the position error per cycle), over the cycles in FORCE mode.

    ``truth_p`` (cycles, d): the simulator's true position at each SYNC (HIL only)."""
    r = run.record
    force = np.asarray(r.force, dtype=bool)
    plan = np.asarray(r.p_plan)[force] if force.any() else np.zeros((0, run.mech.d))
    est = np.asarray(r.p_est)[force] if force.any() else np.zeros((0, run.mech.d))
    fk = np.zeros((0, run.mech.d))
    if force.any():
        # Plain forward kinematics of the same encoder readings (the baseline), after the run.
        lm = np.asarray(r.lm)[force]
        ok = np.asarray(r.lm_valid)[force].all(axis=-1)
        fk = np.full(plan.shape, np.nan)
        if ok.any():
            fk[ok] = forward_batch(run.mech, lm[ok], plan[ok])
    out: dict[str, Any] = {}
    if truth_p is not None and len(truth_p) == len(force):
        tru = np.asarray(truth_p)[force]
        out["tracking_rms"] = {"estimate": _rms(est - plan), "truth": _rms(tru - plan)}
        out["tracking_max"] = {"estimate": _max(est - plan), "truth": _max(tru - plan)}
        out["estimator_rms"] = _rms(est - tru)
        out["fk_rms"] = _rms(fk - tru)
    else:
        out["tracking_rms"] = {"estimate": _rms(est - plan), "truth": None}
        out["tracking_max"] = {"estimate": _max(est - plan), "truth": None}
        out["estimator_rms"] = None
        out["fk_rms"] = None
    if amplitude:
        out["tracking_rms_rel"] = {k: (None if v is None else v / amplitude) for k, v in out["tracking_rms"].items()}
    tp = np.asarray(r.tension_pred)[force] if force.any() else np.zeros((0, 2 * run.mech.n))
    out["min_tension"] = min_tension
    out["min_predicted_tension"] = float(tp.min()) if tp.size else None
    out["slack_events"] = slack_events
    timing = run.stats.summary()
    out["deadline_misses"] = run.stats.misses
    out["cycles"] = run.cycles
    out.update({k: timing[k] for k in ("period_p50_us", "period_p99_us", "period_max_us", "compute_p99_us")})
    out["timing"] = timing
    out["bus_load"] = (bus_bits / (elapsed * bitrate)) if elapsed > 0 else None
    out["estop"] = None if run.estop is None else {"reason": run.estop.reason.name.lower(),
                                                   "detail": run.estop.detail, "category": run.estop.category,
                                                   "controlled": run.estop.controlled,
                                                   "overtook": None if run.estop.overtook is None
                                                   else run.estop.overtook.name.lower()}
    out["frames_rejected"] = int(sum(run.rejects.values()) + sum(run.node_rejects.values()))
    out["rejects"] = {"controller": dict(run.rejects), "nodes": dict(run.node_rejects)}
    out["guard"] = {"tripped_at": run.guard_tripped_at, "time_scale": run.guard_time_scale,
                    "stopped": run.guard_stopped}
    out["innovation"] = {"gated_cycles": {str(i): v for i, v in run.gated.items()},
                         "d2_max": {str(i): v for i, v in run.innovation_max.items()},
                         "gate": run.control.innovation_gate}
    out["force_saturations"] = run.force_saturations
    out["late_feedback_cycles"] = run.stats.late_feedback
    # how the plant's dt was timed: by the bus's echo of each SYNC, or the controller's clock
    out["sync_timing"] = {"bus_echo_cycles": run.sync_echo_cycles,
                          "clock_cycles": run.cycles - run.sync_echo_cycles}
    out["node_states"] = dict(run.node_states)
    out["node_faults"] = dict(run.node_faults)
    out["completed"] = bool(run.finished and run.estop is None and not run.guard_stopped)
    return out


def exit_code(s: dict[str, Any]) -> int:
    """The run's exit code from its summary: 5 after an e-stop, 6 when the guard, Ctrl-C or
    SIGTERM stopped it before the plan's end, else 0."""
    from cableloop.errors import EXIT_ESTOP, EXIT_GUARD

    if s["estop"]:
        return EXIT_ESTOP
    if not s["completed"] or s["guard"]["stopped"]:
        return EXIT_GUARD
    return 0
