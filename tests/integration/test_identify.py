"""``cableloop identify`` on a HIL plant with a hidden truth: the parameters it recovers, the
config it writes, and tracking with that config against the controller that knows the truth."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from cableloop.cli import main
from cableloop.config import load_config
from cableloop.mechanism.geometry import Mechanism
from cableloop.mechanism.modes import rigid_modes
from tests.conftest import CONFIGS

HIDDEN = {
    "planar": {"mechanism": {"end_effector_mass": 0.29, "actuator_mass": 0.56},
               "spring": {"preload": 17.5, "stiffness": 40.0},
               "sim": {"carriage_friction": 0.8, "carriage_viscous": 1.5}},
    "spatial": {"mechanism": {"end_effector_mass": 0.34, "actuator_mass": 0.68},
                "spring": {"preload": 26.0, "stiffness": 40.0},
                "sim": {"carriage_friction": 0.8, "carriage_viscous": 1.5}},
}
"""the prototypes: every parameter off the shipped config (masses +13-16 %, preload -12.5 %,
springs 40 N/m where the config has 0, friction where it has none)"""


def _toml(tables: dict) -> str:
    return "".join(f"[{s}]\n" + "".join(f"{k} = {v!r}\n" for k, v in t.items()) for s, t in tables.items())


def _hil(capsys, *args: str) -> dict:
    assert main(["hil", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.fixture(scope="module", params=["planar", "spatial"])
def identified(request, tmp_path_factory):
    name = request.param
    d = tmp_path_factory.mktemp(f"identify-{name}")
    truth = d / "truth.toml"
    truth.write_text(_toml(HIDDEN[name]))
    out = d / "calibrated.toml"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["identify", str(CONFIGS / f"{name}.toml"), "--plant", str(truth), "--out", str(out),
                   "--plot", str(d / "fit.png"), "--json"])
    assert rc == 0
    return name, truth, out, json.loads(buf.getvalue()), d


def test_identify_recovers_the_hidden_plant(identified):
    """Masses and preloads within 3 %, stiffness within 10 % (or 5 N/m), friction within 10 %
    (or 0.1 N), every actuator; standard errors reported for each."""
    name, _, out, r, d = identified
    h = HIDDEN[name]
    n = 2 if name == "planar" else 3
    assert r["end_effector_mass"] == pytest.approx(h["mechanism"]["end_effector_mass"], rel=0.03)
    for key, sec, rel, absolute in (("actuator_mass", "mechanism", 0.03, 0.0), ("preload", "spring", 0.03, 0.0),
                                    ("stiffness", "spring", 0.10, 5.0), ("carriage_friction", "sim", 0.10, 0.1),
                                    ("carriage_viscous", "sim", 0.10, 0.1)):
        vals = np.array(r[key])
        assert vals.shape == (n,) and len(r[f"{key}_std"]) == n
        err = np.abs(vals - h[sec][key])
        assert np.all((err <= rel * h[sec][key]) | (err <= absolute)), (key, vals.tolist())
        assert all(s > 0 for s in r[f"{key}_std"])
    e = r["experiment"]
    cfg = load_config(CONFIGS / f"{name}.toml")
    assert e["slack_events"] == 0 and e["min_tension"] >= cfg.control.tension_margin
    assert e["min_tension_is"] == "true (HIL)" and e["duration"] >= 20
    # the identified model's force-mode frequencies against the truth's, computed here
    t = load_config(CONFIGS / f"{name}.toml")
    import dataclasses

    tm = Mechanism.from_sections(dataclasses.replace(t.mechanism, **h["mechanism"]),
                                 dataclasses.replace(t.spring, **h["spring"]))
    want = sorted(float(w) for w in rigid_modes(tm, tm.p_ref).omega)
    assert r["natural_frequencies"]["measured"] == pytest.approx(want, rel=0.03)
    assert (d / "fit.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    cal = load_config(out)
    assert cal.mechanism.end_effector_mass == pytest.approx(r["end_effector_mass"])
    assert cal.control.carriage_friction == pytest.approx(np.mean(r["carriage_friction"]))
    assert cal.sim.carriage_friction == cal.control.carriage_friction


def test_the_calibrated_config_tracks_as_well_as_knowing_the_truth(identified, capsys):
    """On the hidden plant: CONFIG as shipped, the calibrated config, and a config holding the
    truth itself (every parameter, the friction compensated). Calibrated ≤ 2× the truth's
    tracking, and far better than the uncalibrated config."""
    name, truth, out, _, d = identified
    text = out.read_text()
    import re

    h = HIDDEN[name]
    for sec in h.values():
        for k, v in sec.items():
            text = re.sub(rf"^{k} = .*$", f"{k} = {v!r}", text, flags=re.M)
    perfect = d / "perfect.toml"
    perfect.write_text(text)
    shipped = _hil(capsys, str(CONFIGS / f"{name}.toml"), "--plant", str(truth))
    calibrated = _hil(capsys, str(out), "--plant", str(truth))
    knows = _hil(capsys, str(perfect), "--plant", str(truth))
    for s in (shipped, calibrated, knows):
        assert s["completed"] and s["slack_events"] == 0
    tr = {k: s["tracking_rms_rel"]["truth"] for k, s in (("shipped", shipped), ("cal", calibrated),
                                                          ("truth", knows))}
    assert tr["cal"] <= 2 * tr["truth"], tr
    assert tr["cal"] < 0.1 * tr["shipped"], tr


@pytest.mark.parametrize(("extra", "named"), [
    (["--duration", "1"], "--duration"), (["--amplitude", "-0.1"], "--amplitude"),
    (["--amplitude", "nan"], "--amplitude"), (["--out", "/nonexistent/dir/c.toml"], "--out"),
    (["--out", "c.txt"], "--out"), (["--plant", "/nonexistent.toml"], "nonexistent"),
])
def test_bad_input_exits_2_before_anything_moves(capsys, extra, named, tmp_path):
    args = ["identify", str(CONFIGS / "planar.toml"), "--out", str(tmp_path / "c.toml"), *extra]
    t0 = time.perf_counter()
    rc = main(args)
    err = capsys.readouterr().err
    assert rc == 2 and named in err and "Traceback" not in err, err
    assert time.perf_counter() - t0 < 5.0 and not (tmp_path / "c.toml").exists()
