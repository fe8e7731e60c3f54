"""Planned motions in the elastic simulator: no slack, true tension ≥ margin − 0.5 N, on the
controller's own plant and on a plant whose parameters differ from the config's."""

from __future__ import annotations

import numpy as np
import pytest

from cableloop.app import compose
from cableloop.app.hil import run_hil
from cableloop.config import apply_plant
from cableloop.controller.planner import GeometricPath, PlanLimits, plan, shortest_quintic
from cableloop.controller.trajectory import Quintic
from tests.conftest import CONFIGS
from tests.controller.test_planner import HEADROOM, MOVES, circle, edge_point

# A prototype as built: heavier end-effector, weaker springs, stiffer cables than the config says.
TRUTH = """[mechanism]
end_effector_mass = {mp}
[spring]
preload = {fo}
[sim]
cable_ea = {ea}
"""


def _plant(rig, tmp_path):
    m, s, sim = rig.cfg.mechanism, rig.cfg.spring, rig.cfg.sim
    f = tmp_path / "truth.toml"
    f.write_text(TRUTH.format(mp=1.03 * m.end_effector_mass, fo=0.98 * s.preload, ea=1.2 * sim.cable_ea))
    return compose.build(rig.cfg, f)


def _model_error(rig, traj, dt=1e-3):
    """N: how far the plant's own rigid Eq. 10 falls below the controller's along ``traj`` (the
    share of a tension shortfall the parameter mismatch explains; 0 on the model's plant)."""
    from cableloop.mechanism.dynamics import dynamic_cable_forces

    s = traj.sample(np.arange(0.0, traj.duration + dt / 2, dt))
    f_model = np.concatenate(dynamic_cable_forces(rig.mech, s.p, s.a), -1)
    f_plant = np.concatenate(dynamic_cable_forces(rig.plant_mech, s.p, s.a), -1)
    return max(0.0, float(np.max(f_model - f_plant)))


def _check(rig, traj, margin):
    s = run_hil(rig, traj).summary
    allowed = margin - 0.5 - _model_error(rig, traj)
    assert s["completed"] and not s["estop"], s["estop"]
    assert s["slack_events"] == 0 and s["min_tension"] >= allowed, (s["min_tension"], s["slack_events"], allowed)
    assert s["guard"]["tripped_at"] is None
    return s


@pytest.mark.parametrize("kind", ["planar", "spatial"])
@pytest.mark.parametrize("plant", ["model", "mismatched"])
def test_planned_moves_and_laps_stay_taut(kind, plant, tmp_path):
    """On the model's plant at the default margin; on the mismatched one (its Eq. 10 forces up to
    ~0.4 N below the model's at these speeds) with 0.5 N more: a plan is as good as the model's
    parameters, so a prototype's margin carries their uncertainty. Either way the true tension
    stays within 0.5 N of the margin, less what the mismatch explains, and never slack."""
    rig = compose.load(CONFIGS / f"{kind}.toml")
    run_rig = rig if plant == "model" else _plant(rig, tmp_path)
    mech, ctl = rig.mech, rig.cfg.control
    extra = HEADROOM if plant == "model" else HEADROOM + 0.5
    lim = PlanLimits.from_control(ctl, margin=ctl.tension_margin + extra)
    paths = [np.stack([mech.p_ref, edge_point(rig, d)]) for d in MOVES[kind]] + [circle(mech)]
    for pts in paths:
        pl = plan(mech, ctl, GeometricPath(pts), lim)
        _check(run_rig, pl.trajectory(), lim.margin)
        if plant == "mismatched":
            assert _model_error(run_rig, pl.trajectory()) > 0.1  # the mismatch is real on this path


def test_the_quintic_at_its_limit_rings_where_the_plan_does_not():
    """Spatial, towards the (1,1,1) edge, cables as lightly damped as the smoothing is designed for
    (ζ ≈ 0.6 % on the end-effector-on-cable mode: `cable_damping` 0.02 per side): the shortest
    quintic move of the rigid model (``cable_stiffness`` 0) rings the cables far below the margin
    in the elastic plant; the shortest of the pre-flight on elastic cables and the plan (faster in
    its rigid optimum, and smoothed) do not."""
    import dataclasses

    rig = compose.load(CONFIGS / "spatial.toml")
    rig = compose.with_plant(rig, apply_plant(rig.cfg, {"sim": {"cable_damping": 0.02}}, "light"), "light")
    mech, ctl = rig.mech, rig.cfg.control
    lim = PlanLimits.from_control(ctl, margin=ctl.tension_margin + HEADROOM)
    end = edge_point(rig, MOVES["spatial"][1])
    rigid = shortest_quintic(mech, dataclasses.replace(ctl, cable_stiffness=0.0), lim, mech.p_ref, end)
    q = shortest_quintic(mech, ctl, lim, mech.p_ref, end)
    assert q > 1.05 * rigid
    sr = run_hil(rig, Quintic(mech.p_ref, end, rigid), force=True).summary
    sq = _check(rig, Quintic(mech.p_ref, end, q), lim.margin)
    pl = plan(mech, ctl, GeometricPath(np.stack([mech.p_ref, end])), lim)
    sp = _check(rig, pl.trajectory(), lim.margin)
    assert sr["min_tension"] < lim.margin - 0.5 < min(sq["min_tension"], sp["min_tension"]), \
        (sr["min_tension"], sq["min_tension"], sp["min_tension"])
