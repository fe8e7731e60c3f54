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

pytestmark = pytest.mark.xdist_group("identify")  # one worker: each config's experiment runs once

HIDDEN = {
    "planar": {"mechanism": {"end_effector_mass": 0.29, "actuator_mass": [0.56, 0.53]},
               "spring": {"preload": [17.5, 18.4], "stiffness": [40.0, 30.0]},
               "sim": {"carriage_friction": [0.6, 1.1], "carriage_breakaway": [0.75, 1.3],
                       "carriage_viscous": [1.2, 2.0], "deflection_offset": [2e-4, -1.5e-4],
                       "deflection_gain": [1.02, 0.97]}},
    "spatial": {"mechanism": {"end_effector_mass": 0.34, "actuator_mass": [0.68, 0.64, 0.7]},
                "spring": {"preload": [26.0, 27.5, 25.0], "stiffness": [40.0, 30.0, 45.0]},
                "sim": {"carriage_friction": [0.6, 1.1, 0.9], "carriage_breakaway": [0.75, 1.3, 1.1],
                        "carriage_viscous": [1.2, 2.0, 1.6], "deflection_offset": [2e-4, -1.5e-4, 1e-4],
                        "deflection_gain": [1.02, 0.97, 1.0]}},
}
"""the prototypes: every parameter off the shipped config and different per actuator (masses
+6-17 %, preloads -8..-17 %, springs 30-45 N/m where the config has 0, friction -25..+38 % with
its Stribeck breakaway, spring sensors off by 0.1-0.2 mm and 2-3 % in gain)"""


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
        vals, want = np.array(r[key]), np.broadcast_to(np.array(h[sec][key]), (n,))
        assert vals.shape == (n,) and len(r[f"{key}_std"]) == n
        err = np.abs(vals - want)
        assert np.all((err <= rel * want) | (err <= absolute)), (key, vals.tolist(), want.tolist())
        assert all(s > 0 for s in r[f"{key}_std"])
    # spring sensors: offsets within 2 µm, gains within 0.2 %
    assert np.abs(np.array(r["deflection_offset"]) - h["sim"]["deflection_offset"]).max() < 2e-6, r
    assert np.abs(np.array(r["deflection_gain"]) - h["sim"]["deflection_gain"]).max() < 2e-3, r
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
    assert cal.mechanism.end_effector_mass == pytest.approx(r["end_effector_mass"], rel=1e-5)
    # written per actuator, as identified (6 significant digits)
    assert cal.mechanism.actuator_mass == pytest.approx(r["actuator_mass"], rel=1e-5)
    assert cal.spring.preload == pytest.approx(r["preload"], rel=1e-5)
    assert cal.control.carriage_friction == pytest.approx(r["carriage_friction"], rel=1e-5)
    assert cal.control.deflection_gain == pytest.approx(r["deflection_gain"], rel=1e-5)
    assert cal.sim.carriage_friction == cal.control.carriage_friction


def test_the_calibrated_config_tracks_as_well_as_knowing_the_truth(identified, capsys):
    """On the hidden plant: CONFIG as shipped, the calibrated config, and a config holding the
    truth itself (every parameter, the friction compensated, the spring sensors' calibration).
    Calibrated ≤ 2× the truth's tracking, and far better than the uncalibrated config."""
    name, truth, out, _, d = identified
    text = out.read_text()
    import re

    h = HIDDEN[name]
    for sec in h.values():
        for k, v in sec.items():
            text = re.sub(rf"^{k} = .*$", f"{k} = {v!r}", text, flags=re.M)
    perfect = d / "perfect.toml"
    perfect.write_text(text)
    # the shipped config: on the hidden plant its spring sensors' errors are an innovation stop, so
    # its tracking is measured on the same plant with ideal sensors
    assert main(["hil", str(CONFIGS / f"{name}.toml"), "--plant", str(truth), "--json"]) == 5
    stopped = json.loads(capsys.readouterr().out)
    assert not stopped["completed"] and stopped["estop"]["reason"] == "innovation", stopped["estop"]
    ideal = d / "ideal_sensors.toml"
    ideal.write_text(_toml({sec: {k: v for k, v in t.items() if not k.startswith("deflection_")}
                            for sec, t in h.items()}))
    shipped = _hil(capsys, str(CONFIGS / f"{name}.toml"), "--plant", str(ideal))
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
