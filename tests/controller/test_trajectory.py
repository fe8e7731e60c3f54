"""Trajectories: derivatives by finite differences, rest at both ends, bad input."""

import math

import numpy as np
import pytest

from cableloop.controller.trajectory import Quintic, Sequence, Sinusoid, Waypoints, dominant_frequency, load_waypoints
from cableloop.errors import ConfigError

TRAJS = {
    "sinusoid": lambda: Sinusoid(np.array([1.0, 1.0]), 0.1, 12.0, periods=3, ramp_periods=2),
    "sinusoid3d": lambda: Sinusoid(np.array([1.0, 1.0, 1.0]), 0.05, 20.0, periods=0, ramp_periods=1),
    "quintic": lambda: Quintic(np.array([0.0, 0.0, 0.0]), np.array([0.05, -0.02, 0.01]), 0.8),
    "waypoints": lambda: Waypoints(np.array([0.0, 0.5, 1.2, 2.0]),
                                   np.array([[0.0, 0.0], [0.05, 0.02], [0.0, 0.06], [-0.03, 0.0]])),
    "sequence": lambda: Sequence([Quintic(np.zeros(2), np.array([0.05, 0.0]), 0.5),
                                  Sinusoid(np.array([0.0, 1.0]), 0.03, 15.0, periods=1, ramp_periods=1,
                                           centre=np.array([0.05, 0.0]))]),
}


@pytest.mark.parametrize("name", sorted(TRAJS))
def test_derivatives_by_central_differences(name):
    tr = TRAJS[name]()
    h = 1e-5
    t = np.linspace(h, tr.duration - h, 97)
    s, sp, sm = tr.sample(t), tr.sample(t + h), tr.sample(t - h)
    scale_v = np.max(np.abs(s.v)) + 1e-12
    scale_a = np.max(np.abs(s.a)) + 1e-12
    np.testing.assert_allclose((sp.p - sm.p) / (2 * h), s.v, atol=1e-6 * scale_v + 1e-9)
    np.testing.assert_allclose((sp.v - sm.v) / (2 * h), s.a, atol=1e-5 * scale_a + 1e-7)


@pytest.mark.parametrize("name", sorted(TRAJS))
def test_starts_and_ends_at_rest(name):
    tr = TRAJS[name]()
    for t in (0.0, tr.duration, -1.0, tr.duration + 1.0):
        s = tr.sample(t)
        assert np.allclose(s.v, 0, atol=1e-9) and np.allclose(s.a, 0, atol=1e-7), (t, s)


def test_sinusoid_is_the_papers_between_the_ramps():
    tr = Sinusoid(np.array([3.0, 4.0]), 0.2, 10.0, periods=2, ramp_periods=1)
    T = 2 * math.pi / 10.0
    t = np.linspace(T, 3 * T, 50)
    e = np.array([0.6, 0.8])
    np.testing.assert_allclose(tr.sample(t).p, 0.2 * np.sin(10 * t)[:, None] * e, atol=1e-12)
    np.testing.assert_allclose(tr.sample(t).a, -100 * tr.sample(t).p, atol=1e-10)
    assert tr.duration == pytest.approx(4 * T)
    assert dominant_frequency(tr) == pytest.approx(10.0, rel=0.08)  # 4 periods: coarse spectrum


def test_waypoints_pass_through_points(tmp_path):
    f = tmp_path / "w.csv"
    f.write_text("t,x,y\n0,0,0\n0.5,0.05,0.02\n1.0,0.0,0.04\n1.6,0,0\n")
    w = load_waypoints(f, 2)
    np.testing.assert_allclose(w.sample(np.array([0.0, 0.5, 1.0, 1.6])).p,
                               [[0, 0], [0.05, 0.02], [0, 0.04], [0, 0]], atol=1e-12)


@pytest.mark.parametrize("text,match", [
    ("t,x\n0,0\n", "header t,x,y"),
    ("t,x,y\n0,0,0\n0,1,1\n", "increase strictly"),
    ("t,x,y\n0,0,0\n1,a,1\n", "line 3"),
    ("t,x,y\n0,0,0\n", "two points"),
])
def test_bad_csv(tmp_path, text, match):
    f = tmp_path / "w.csv"
    f.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_waypoints(f, 2)


def test_bad_parameters():
    with pytest.raises(ConfigError, match="--omega"):
        Sinusoid(np.array([1.0, 0.0]), 0.1, -1.0)
    with pytest.raises(ConfigError, match="--amplitude"):
        Sinusoid(np.array([1.0, 0.0]), 0.0, 1.0)
    with pytest.raises(ConfigError, match="do not join"):
        Sequence([Quintic(np.zeros(2), np.ones(2), 1.0), Quintic(np.zeros(2), np.ones(2), 1.0)])


@pytest.mark.parametrize("name", sorted(TRAJS))
def test_per_cycle_sample1_is_sample(name):
    """The per-cycle scalar path (compiled for the sinusoid) against the vectorised one."""
    from cableloop.controller.trajectory import sample1

    traj = TRAJS[name]()
    rng = np.random.default_rng(5)
    ts = np.concatenate([[-0.1, 0.0, traj.duration, traj.duration + 0.3], rng.uniform(0, traj.duration, 40)])
    ref = traj.sample(ts)
    for k, t in enumerate(ts):
        p, v, a = sample1(traj, float(t))
        np.testing.assert_allclose(p, ref.p[k], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(v, ref.v[k], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(a, ref.a[k], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", sorted(TRAJS))
def test_per_cycle_sample2_is_sample_at_both_times(name):
    """The cycle's two-point sampler (one compiled call for the sinusoid) against the
    vectorised path, including pairs that straddle the parts of a sequence and the ends."""
    from cableloop.controller.trajectory import sample2

    traj = TRAJS[name]()
    rng = np.random.default_rng(6)
    t1 = np.concatenate([[-0.1, 0.0, traj.duration - 1e-3, traj.duration], rng.uniform(0, traj.duration, 40)])
    t2 = t1 + np.concatenate([[0.05, 1.5e-3, 2e-3, 0.3], rng.uniform(0, 0.5, 40)])
    r1, r2 = traj.sample(t1), traj.sample(t2)
    for k in range(len(t1)):
        got = sample2(traj, float(t1[k]), float(t2[k]))
        for (p, v, a), ref in zip(got, (r1, r2)):
            np.testing.assert_allclose(p, ref.p[k], rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(v, ref.v[k], rtol=1e-12, atol=1e-14)
            np.testing.assert_allclose(a, ref.a[k], rtol=1e-12, atol=1e-12)
