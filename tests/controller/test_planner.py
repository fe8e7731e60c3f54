"""`cableloop plan`: time-optimal timing under Eqs. 10-11 (TOPP-RA), checked against independent
evaluations of the model (dense samples of Eq. 10 / Eq. 11, bisected quintic moves)."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from cableloop.app import compose
from cableloop.cli import main
from cableloop.controller.planner import GeometricPath, PlanLimits, constant_speed, load_path, plan, shortest_quintic
from cableloop.controller.preflight import preflight
from cableloop.controller.trajectory import Quintic, Waypoints, load_waypoints
from cableloop.errors import InfeasibleError
from cableloop.mechanism.dynamics import actuator_force, dynamic_cable_forces
from cableloop.mechanism.statics import in_workspace
from tests.conftest import CONFIGS

HEADROOM = 0.25  # the plan command's default margin above tension_margin
MOVES = {"planar": [(1.0, 0.0), (1.0, 1.0)], "spatial": [(1.0, 0.0, 0.0), (1.0, 1.0, 1.0)]}


def _rig(kind):
    return compose.load(CONFIGS / f"{kind}.toml")


def _limits(rig, **kw):
    return PlanLimits.from_control(rig.cfg.control, margin=rig.cfg.control.tension_margin + HEADROOM, **kw)


def edge_point(rig, direction, fraction=0.8):
    """``fraction`` of the way from the reference to the static workspace's edge (cable forces ≥ the
    planning margin) along ``direction``, by bisection on the model's statics."""
    mech = rig.mech
    e = np.asarray(direction, float) / np.linalg.norm(direction)
    margin = rig.cfg.control.tension_margin + HEADROOM
    lo, hi = 0.0, 2.0 * mech.size
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        p = mid * e
        ok = bool(mech.contains(p[None], margin=1e-6)[0] and in_workspace(mech, p[None], margin)[0])
        lo, hi = (mid, hi) if ok else (lo, mid)
    return fraction * lo * e


def _forces(mech, traj, dt=2.5e-4):
    s = traj.sample(np.arange(0.0, traj.duration + dt / 2, dt))
    fa, fb = dynamic_cable_forces(mech, s.p, s.a)
    return np.concatenate([fa, fb], -1).min(), np.abs(actuator_force(mech, s.p, s.v, s.a)).max()


@pytest.mark.parametrize("kind", ["planar", "spatial"])
def test_straight_moves_are_tight_and_beat_the_quintic(kind):
    rig = _rig(kind)
    mech, ctl = rig.mech, rig.cfg.control
    lim = _limits(rig)
    for direction in MOVES[kind]:
        end = edge_point(rig, direction)
        pl = plan(mech, ctl, GeometricPath(np.stack([mech.p_ref, end])), lim)
        traj = pl.trajectory()
        fmin, fm = _forces(mech, traj)  # densely, 4x the pre-flight's rate
        elastic = preflight(mech, ctl, traj).min_cable_force_elastic  # the cable mode's ringing besides
        assert lim.margin - 0.01 <= min(fmin, elastic) <= lim.margin + 0.03, (fmin, elastic)  # tight, not beyond
        assert fm <= ctl.force_limit
        assert np.linalg.norm(traj.sample(traj.duration).p - end) < 1e-9
        # 1.1x faster: refused by the pre-flight at the config's own margin
        fast = preflight(mech, ctl, Waypoints(pl.t / 1.1, pl.p))
        assert not fast.ok and any("Eq. 10" in p for p in fast.problems), fast.problems
        # the shortest quintic move under the same limits, checked apart: feasible at q, not 1 % faster
        q = shortest_quintic(mech, ctl, lim, mech.p_ref, end)
        assert _forces(mech, Quintic(mech.p_ref, end, q))[0] >= lim.margin - 1e-3
        faster = preflight(mech, ctl, Quintic(mech.p_ref, end, 0.99 * q))
        assert min(faster.min_cable_force, faster.min_cable_force_elastic) < lim.margin
        assert pl.rigid_duration <= 0.85 * q, (pl.rigid_duration, q)  # the time-optimal timing
        # smoothing costs its window, and the elastic check a stretch of under 3 %: the price of cables
        # that do not ring
        assert pl.duration <= 1.03 * (pl.rigid_duration + lim.smooth) + 0.002, (pl.duration, pl.rigid_duration)
        assert pl.stretch <= 1.03
        assert any(b["constraint"].startswith("cable") for b in pl.binding), pl.binding


def circle(mech, radius=0.08, laps=3, per_lap=72):
    th = np.linspace(0.0, 2 * np.pi * laps, per_lap * laps + 1)
    pts = np.zeros((th.size, mech.d))
    pts[:, 0] = radius * (1.0 - np.cos(th))  # through the reference
    pts[:, 1] = radius * np.sin(th)
    return pts


@pytest.mark.parametrize("kind", ["planar", "spatial"])
def test_a_lap_of_a_circle_beats_the_best_constant_speed_lap(kind):
    rig = _rig(kind)
    mech, ctl = rig.mech, rig.cfg.control
    lim = _limits(rig)
    path = GeometricPath(circle(mech))
    v = constant_speed(mech, path, lim)
    # v independently: at s̈ = 0 the cable forces along the path at v touch the margin, at 1.01 v fall below
    s = np.linspace(0.0, path.length, 20000)
    for scale, cmp in ((1.0, lambda f: f >= lim.margin - 1e-3), (1.01, lambda f: f < lim.margin)):
        fa, fb = dynamic_cable_forces(mech, path(s), path(s, 2) * (scale * v) ** 2)
        assert cmp(min(fa.min(), fb.min()))
    pl = plan(mech, ctl, path, lim)
    lap = path.length / 3
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pl.p, axis=0), axis=1))])
    t1, t2 = np.interp([lap, 2 * lap], arc, pl.t)
    assert t2 - t1 < 0.99 * lap / v, (t2 - t1, lap / v)  # v is the rigid model's; the plan passes the elastic check too
    assert _forces(mech, pl.trajectory())[0] >= lim.margin - 0.01


def test_speed_limits_bind():
    rig = _rig("planar")
    mech, ctl = rig.mech, rig.cfg.control
    end = edge_point(rig, (1.0, 0.0))
    pl = plan(mech, ctl, GeometricPath(np.stack([mech.p_ref, end])), _limits(rig, speed_limit=1.0))
    s = pl.trajectory().sample(np.arange(0.0, pl.duration, 1e-4))
    vmax = np.linalg.norm(s.v, axis=-1).max()
    assert 0.98 <= vmax <= 1.0 + 1e-6
    assert "speed" in {b["constraint"] for b in pl.binding}


@pytest.mark.parametrize("kind", ["planar", "spatial"])
def test_paths_outside_the_workspace_or_stroke_are_refused(kind):
    rig = _rig(kind)
    mech = rig.mech
    out = np.zeros(mech.d)
    out[0] = 1.2 * mech.size
    with pytest.raises(InfeasibleError, match="hull"):
        plan(rig.mech, rig.cfg.control, GeometricPath(np.stack([mech.p_ref, out])), _limits(rig))
    end = edge_point(rig, np.eye(mech.d)[0])
    with pytest.raises(InfeasibleError, match="stroke"):
        plan(rig.mech, rig.cfg.control, GeometricPath(np.stack([mech.p_ref, end])),
             PlanLimits.from_control(rig.cfg.control, stroke_limit=0.01))


def test_cli_writes_the_plan_hil_reads(tmp_path, capsys):
    out = tmp_path / "plan.csv"
    png = tmp_path / "plan.png"
    rc = main(["plan", str(CONFIGS / "planar.toml"), "--to", "0.2,0.05", "--out", str(out), "--plot", str(png),
               "--compare", "--json"])
    r = json.loads(capsys.readouterr().out)
    assert rc == 0 and png.stat().st_size > 10_000
    for k in ("duration", "min_cable_force", "max_actuator_force", "binding", "rigid_duration", "margin",
              "quintic_duration"):
        assert k in r
    assert r["margin"] == pytest.approx(0.5 + HEADROOM)
    traj = load_waypoints(out, 2)
    assert traj.duration == pytest.approx(r["duration"], abs=1e-9)
    rig = _rig("planar")
    rep = preflight(rig.mech, rig.cfg.control, traj)
    assert rep.ok and rep.min_cable_force == pytest.approx(r["min_cable_force"], abs=1e-9)


def test_a_two_metre_path_plans_interactively(tmp_path, capsys):
    rig = _rig("planar")
    th = np.linspace(0.0, 2 * np.pi, 40)
    pts = np.stack([0.15 * np.sin(2 * th), 0.15 * np.sin(3 * th)], axis=1)  # a Lissajous figure
    f = tmp_path / "path.csv"
    f.write_text("x,y\n" + "\n".join(f"{x},{y}" for x, y in pts) + "\n")
    assert 1.5 < load_path(f, 2).length < 2.5
    t0 = time.perf_counter()
    rc = main(["plan", str(CONFIGS / "planar.toml"), "--path", str(f), "--out", str(tmp_path / "o.csv"), "--json"])
    wall = time.perf_counter() - t0
    r = json.loads(capsys.readouterr().out)
    assert rc == 0 and r["length"] > 1.5
    assert r["solve_s"] <= 2.0 and wall <= 4.0, (r["solve_s"], wall)
    assert r["min_cable_force"] >= rig.cfg.control.tension_margin + HEADROOM - 1e-9


@pytest.mark.parametrize("argv, field", [
    (["--to", "0.2,nan"], "--to"),
    (["--to", "0.2"], "--to"),
    (["--to", "0.1,0", "--margin", "-1"], "--margin"),
    (["--to", "0.1,0", "--smooth", "inf"], "--smooth"),
    (["--to", "0.1,0", "--jerk", "0"], "--jerk"),
    (["--path", "/nonexistent.csv"], "--path"),
    (["--to", "0.1,0", "--out", "/nonexistent/dir/o.csv"], "--out"),
    (["--path", "BAD"], "--path"),
    (["--path", "ONE"], "--path"),
    (["--path", "BAD", "--compare"], "--compare"),
])
def test_bad_input_exits_2_naming_the_field(argv, field, tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    one = tmp_path / "one.csv"
    one.write_text("x,y\n0,0\n")
    argv = [{"BAD": str(bad), "ONE": str(one)}.get(a, a) for a in argv]
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "o.csv")]
    rc = main(["plan", str(CONFIGS / "planar.toml"), *argv])
    err = capsys.readouterr().err
    assert rc == 2 and field in err and "Traceback" not in err, err
    assert not (tmp_path / "o.csv").exists()


def test_a_refused_move_names_its_fix(capsys):
    rig = _rig("planar")
    rc = main(["hil", str(CONFIGS / "planar.toml"), "--to", "0.2,0", "--move-time", "0.08", "--dry-run", "--json"])
    r = json.loads(capsys.readouterr().out)
    assert rc == 3 and "shortest feasible --move-time" in r["problems"][0]
    mech, ctl = rig.mech, rig.cfg.control
    end = np.array([0.2, 0.0])
    assert preflight(mech, ctl, Quintic(mech.p_ref, end, r["min_move_time"])).ok
    assert not preflight(mech, ctl, Quintic(mech.p_ref, end, 0.99 * r["min_move_time"])).ok
    assert r["optimal_move_time"] < r["min_move_time"]


@pytest.mark.parametrize("kind", ["planar", "spatial"])
def test_an_actuator_force_limit_binds(kind):
    rig = _rig(kind)
    mech, ctl = rig.mech, rig.cfg.control
    end = edge_point(rig, np.eye(mech.d)[0])
    free = plan(mech, ctl, GeometricPath(np.stack([mech.p_ref, end])), _limits(rig))
    limit = 0.5 * free.max_actuator_force
    pl = plan(mech, ctl, GeometricPath(np.stack([mech.p_ref, end])), _limits(rig, force_limit=limit))
    _, fm = _forces(mech, pl.trajectory())
    assert 0.97 * limit <= fm <= limit * 1.001, (fm, limit)
    assert pl.stretch <= 1.02 and pl.duration > free.duration
    assert any(b["constraint"].startswith("actuator") for b in pl.binding), pl.binding


def test_a_jerk_limit_widens_the_smoothing_until_it_holds():
    rig = _rig("planar")
    mech, ctl = rig.mech, rig.cfg.control
    end = edge_point(rig, (1.0, 1.0))
    free = plan(mech, ctl, GeometricPath(np.stack([mech.p_ref, end])), _limits(rig))
    J = 0.3 * free.max_jerk
    pl = plan(mech, ctl, GeometricPath(np.stack([mech.p_ref, end])), _limits(rig, jerk=J))
    dt = 1e-4
    a = pl.trajectory().sample(np.arange(0.0, pl.duration, dt)).a
    jerk = np.linalg.norm(np.diff(a, axis=0), axis=-1).max() / dt
    assert jerk <= 1.1 * J, (jerk, J)  # the written spline, differentiated apart
    assert pl.smooth > free.smooth and pl.duration > free.duration
