"""Bad input is exit 2 naming the field, never a traceback or a huge allocation: binary and
non-UTF-8 configs and CSVs, absurd durations, and a pre-flight that samples a long plan in
bounded memory with the same verdict as one pass."""

from __future__ import annotations

import dataclasses
import tracemalloc

import numpy as np
import pytest

from cableloop.cli import main
from cableloop.config import load_config
from cableloop.controller import preflight as pf
from cableloop.controller.trajectory import Quintic, Sinusoid, Waypoints
from cableloop.mechanism.geometry import Mechanism
from tests.conftest import CONFIGS


@pytest.mark.parametrize("content, words", [
    (b"\xe9l\xe8ve = 1\n", "not UTF-8"),
    (b"[mechanism]\x00\x01\x02", "binary data"),
    (b"\x89PNG\r\n\x1a\n" + bytes(range(256)), "not UTF-8"),
    (b"#" * (2 << 20), "larger than any config"),
])
def test_a_config_that_is_not_utf8_toml_is_exit_2(tmp_path, capsys, content, words):
    f = tmp_path / "bad.toml"
    f.write_bytes(content)
    rc = main(["hil", str(f), "--dry-run"])
    err = capsys.readouterr().err
    assert rc == 2 and words in err and str(f) in err and "Traceback" not in err


@pytest.mark.parametrize("content, words", [
    (b"t,x,y\n0,0,0\n\xff\xfe,1,1\n", "not UTF-8"),
    (b"t,x,y\n0,0,0\x00\n", "binary data"),
    (b"t,x,y\n0,0,0\n1e6,0,0\n", "longer than a plan may be"),
])
def test_a_csv_that_is_not_text_or_too_long_is_exit_2(tmp_path, capsys, content, words):
    f = tmp_path / "plan.csv"
    f.write_bytes(content)
    rc = main(["hil", str(CONFIGS / "planar.toml"), "--csv", str(f), "--dry-run"])
    err = capsys.readouterr().err
    assert rc == 2 and words in err and "--csv" in err and "Traceback" not in err


@pytest.mark.parametrize("args, option", [
    (["--periods", "100000000"], "--periods"),
    (["--omega", "1e-9"], "--periods"),
    (["--amplitude", "inf"], "--amplitude"),
    (["--amplitude", "nan"], "--amplitude"),
    (["--to", "0.01,0", "--move-time", "inf"], "--move-time"),
    (["--to", "0.01,0", "--move-time", "1e9"], "--move-time"),
    (["--fault", "jump:node=1,size=1e300"], "size"),
    (["--fault", "jump:node=1,at=inf"], "at"),
])
def test_absurd_magnitudes_are_exit_2_naming_the_option(capsys, args, option):
    rc = main(["hil", str(CONFIGS / "planar.toml"), *args, "--dry-run"])
    err = capsys.readouterr().err
    assert rc == 2 and option in err and "Traceback" not in err, err


def _mech():
    cfg = load_config(CONFIGS / "planar.toml")
    return cfg, Mechanism.from_sections(cfg.mechanism, cfg.spring)


def _peak(mech, ctl, traj) -> tuple[float, pf.PreflightReport]:
    tracemalloc.start()
    try:
        rep = pf.preflight(mech, ctl, traj)
        return tracemalloc.get_traced_memory()[1], rep
    finally:
        tracemalloc.stop()


def test_preflight_of_a_long_plan_runs_in_bounded_memory():
    """0.25 M and 1 M samples (a sinusoid of 4 and 17 minutes, 4 and 16 chunks): the same peak,
    far below the ~500 MB one pass over the longer takes."""
    cfg, mech = _mech()
    short, _ = _peak(mech, cfg.control, Sinusoid(np.array([1.0, 0.0]), 0.1, 10.0, periods=400))
    long_, rep = _peak(mech, cfg.control, Sinusoid(np.array([1.0, 0.0]), 0.1, 10.0, periods=1600))
    assert rep.samples > 1_000_000 and rep.ok
    assert long_ < short + 5e6 and long_ < 60e6, (short, long_)


@pytest.mark.parametrize("traj", [
    Sinusoid(np.array([1.0, 0.0]), 0.1, 10.0, periods=3),
    Quintic(np.zeros(2), np.array([0.05, -0.03]), 0.4),
    Waypoints(np.array([0.0, 0.3, 0.6, 1.0]), np.array([[0, 0], [0.02, 0.01], [0.04, -0.02], [0.0, 0.0]])),
])
def test_the_chunked_preflight_gives_the_verdict_of_one_pass(monkeypatch, traj):
    cfg, mech = _mech()
    strict = dataclasses.replace(cfg.control, tension_margin=4.5, force_limit=4.0, stroke_limit=0.05)
    one = pf.preflight(mech, strict, traj)
    monkeypatch.setattr(pf, "CHUNK", 97)
    many = pf.preflight(mech, strict, traj)
    assert one.as_dict() == many.as_dict()
    # and the one pass is what direct evaluation over every sample says
    t = np.arange(0.0, traj.duration + 1e-3 - 1e-12, 1e-3)  # up to the first sample at or past the end
    s = traj.sample(t)
    from cableloop.mechanism.dynamics import actuator_force, dynamic_cable_forces

    fa, fb = dynamic_cable_forces(mech, s.p, s.a)
    assert one.samples == len(t)
    assert one.min_cable_force == pytest.approx(float(np.min(np.concatenate([fa, fb], axis=-1))), abs=1e-12)
    assert one.max_actuator_force == pytest.approx(float(np.max(np.abs(actuator_force(mech, s.p, s.v, s.a)))))
