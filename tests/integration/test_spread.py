"""Monte Carlo robustness (``hil --plant-spread``): the draws reach the plant and not the
controller, a trial is reproduced from its plant file, bad spreads are refused before anything
runs."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from cableloop.app.spread import draw_plant, parse_spread
from cableloop.cli import main
from cableloop.config import load_config
from tests.conftest import CONFIGS
from tests.controller.test_hil import TIGHT, TIGHT_SHIPPED

SHORT = ["--periods", "1", "--ramp-periods", "1"]


def _hil(capsys, *args: str) -> tuple[int, dict]:
    rc = main(["hil", *args, *SHORT, "--json"])
    return rc, json.loads(capsys.readouterr().out)


def test_draws_are_uniform_in_their_ranges_and_depend_on_seed_and_trial_only():
    cfg = load_config(CONFIGS / "planar.toml")
    spread = parse_spread(["lab", "stiffness=10:30"])
    mp, fo = cfg.mechanism.end_effector_mass, cfg.spring.preload
    draws = [draw_plant(cfg, spread, 7, i) for i in range(400)]
    x = np.array([d["mechanism"]["end_effector_mass"] for d in draws])
    f = np.array([d["spring"]["preload"] for d in draws])
    c = np.array([d["sim"]["carriage_friction"] for d in draws])
    k = np.array([d["spring"]["stiffness"] for d in draws])
    assert x.min() >= 0.8 * mp and x.max() <= 1.2 * mp and np.ptp(x) > 0.37 * mp
    assert f.min() >= 0.85 * fo and f.max() <= 1.15 * fo and abs(f.mean() - fo) < 0.02 * fo
    assert c.min() >= 0 and c.max() <= 2 and abs(c.mean() - 1) < 0.1  # uniform: mean 1, sd 0.58/√400
    assert k.min() >= 10 and k.max() <= 30
    brk = np.array([d["sim"]["carriage_breakaway"] for d in draws])  # the config's breakaway ratio, 1.0/0.8
    np.testing.assert_allclose(brk, c * cfg.sim.carriage_breakaway / cfg.sim.carriage_friction, rtol=1e-12)
    assert draw_plant(cfg, spread, 7, 3) == draws[3] and draw_plant(cfg, spread, 8, 3) != draws[3]
    assert len({d["sim"]["seed"] for d in draws}) == 400


def test_a_spread_reaches_the_plant_not_the_controller_and_a_trial_reruns_from_its_file(capsys, tmp_path):
    """End-effector mass ±20 %: every trial tracks far worse than the perfect-knowledge bound
    (the controller kept the config's mass); 0 %: within it. Trial 1 rerun alone from the plant
    file the spread wrote gives the very same run."""
    cfg = str(CONFIGS / "planar.toml")
    rc, out = _hil(capsys, cfg, "--plant-spread", "end_effector_mass=20%", "--trials", "2",
                   "--spread-out", str(tmp_path), "--spread-seed", "3")
    assert rc == 0 and out["trials"] == 2 and len(out["runs"]) == 2
    mp = load_config(CONFIGS / "planar.toml").mechanism.end_effector_mass
    for r in out["runs"]:
        assert 0.8 * mp <= r["plant"]["end_effector_mass"] <= 1.2 * mp
        err = abs(r["plant"]["end_effector_mass"] / mp - 1)
        assert r["tracking_rms_rel"] > 10 * TIGHT["planar"] * max(err / 0.2, 0.1), r
    assert out["tracking_rms_rel"]["max"] == max(r["tracking_rms_rel"] for r in out["runs"])
    rc, one = _hil(capsys, cfg, "--plant", out["runs"][1]["plant_file"])
    assert rc == 0
    assert one["tracking_rms"]["truth"] == out["runs"][1]["tracking_rms"]
    assert one["min_tension"] == out["runs"][1]["min_tension"]
    rc, zero = _hil(capsys, str(CONFIGS / "spatial.toml"), "--plant-spread", "preload=0%", "--trials", "1")
    assert rc == 0 and zero["runs"][0]["tracking_rms_rel"] < TIGHT_SHIPPED["spatial"], zero["runs"][0]
    assert zero["slack_trials"] == 0 and zero["min_tension"]["min"] > 0


def test_an_estop_in_any_trial_is_the_exit_code(capsys):
    rc, out = _hil(capsys, str(CONFIGS / "planar.toml"), "--plant-spread", "lab", "--trials", "1",
                   "--fault", "break:cable=a1,at=1.0")
    assert rc == 5 and out["estop_trials"] == 1 and out["runs"][0]["estop"], out["runs"]
    assert out["exit_code"] == 5


@pytest.mark.parametrize(("spec", "named"), [
    ("mass=10%", "unknown key 'mass'"),
    ("end_effector_mass=120%", "0 <= P < 100"),
    ("preload=5:1", "LO 5 > HI 1"),
    ("preload=abc", "expected P% (relative) or LO:HI"),
    ("preload=1:nan", "finite"),
    ("end_effector_mass=-1:0.1", "end_effector_mass"),
    ("end_effector_mass", "expected KEY=P%"),
])
def test_bad_spreads_are_refused_before_anything_runs(capsys, spec, named):
    t0 = time.perf_counter()
    rc = main(["hil", str(CONFIGS / "planar.toml"), "--plant-spread", spec, "--trials", "3"])
    err = capsys.readouterr()
    assert rc == 2 and named in err.err and "Traceback" not in err.err, err.err
    assert "trial 1/" not in err.err and time.perf_counter() - t0 < 5.0


@pytest.mark.parametrize("extra", [["--trials", "0"], ["--trials", "100000"], ["--can-log", "x.log"]])
def test_bad_trial_options_exit_2(capsys, extra, tmp_path):
    rc = main(["hil", str(CONFIGS / "planar.toml"), "--plant-spread", "lab", *extra])
    err = capsys.readouterr().err
    assert rc == 2 and ("--trials" in err or "--can-log" in err) and "trial 1/" not in err, err
