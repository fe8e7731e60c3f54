import json
import subprocess
import sys

import pytest

from cableloop.app.compose import load
from cableloop.cli import main
from cableloop.mechanism.frequency import direction_vector, feasible_frequency
from tests.conftest import CONFIGS, ROOT


def run_json(capsys, *argv):
    rc = main(list(argv))
    out = capsys.readouterr().out
    return rc, json.loads(out)


@pytest.mark.parametrize("direction", ["centre", "diagonal"])
def test_limits_json_planar(capsys, direction):
    cfg = CONFIGS / "planar.toml"
    rc, out = run_json(capsys, "analyze", "limits", str(cfg), "--direction", direction, "--json")
    assert rc == 0
    assert set(out) >= {"omega_max", "omega_max_paper", "fm_max", "fm_max_paper", "amplitude", "direction"}
    mech = load(cfg).mech
    assert out["amplitude"] == pytest.approx(mech.size)
    ref = feasible_frequency(mech, direction_vector(mech, direction), mech.size)
    assert out["omega_max"] == pytest.approx(ref.omega_max)
    assert out["omega_max_paper"] == pytest.approx(ref.omega_max, rel=1e-9)


def test_limits_spatial_diagonal_needs_amplitude(capsys):
    rc = main(["analyze", "limits", str(CONFIGS / "spatial.toml"), "--direction", "diagonal", "--json"])
    assert rc == 2
    assert "amplitude" in json.loads(capsys.readouterr().out)["error"]
    rc, out = run_json(capsys, "analyze", "limits", str(CONFIGS / "spatial.toml"), "--direction", "diagonal",
                       "--amplitude", "0.1", "--json")
    assert rc == 0 and out["fm_max_paper"] == pytest.approx(out["fm_max"], rel=1e-9)


def test_limits_amplitude_outside_workspace(capsys):
    rc = main(["analyze", "limits", str(CONFIGS / "planar.toml"), "--direction", "diagonal",
               "--amplitude", "0.5"])
    assert rc == 2


def test_modes_json(capsys):
    rc, out = run_json(capsys, "analyze", "modes", str(CONFIGS / "paper/fig6_planar.toml"), "--at", "0,0",
                       "--model", "paper", "--json")
    assert rc == 0
    assert out["omega"] == pytest.approx([(1 / (2 * 2**0.5)) ** 0.5] * 2) == out["omega_paper"]
    assert len(out["shapes"]) == 2 and all(len(s) == 2 for s in out["shapes"])


@pytest.mark.parametrize("name", ["planar", "spatial", "paper/fig6_planar"])
def test_modes_force_model_is_the_default(capsys, name):
    """At the reference Jlᵀ Jl = E for both mechanisms (the loops' unit vectors are orthonormal
    there), so the force-mode mass is (mp + mm) E and ω_force = ω_paper·√(mp / (mp + mm))."""
    from cableloop.config import load_config

    m = load_config(CONFIGS / f"{name}.toml").mechanism
    at = "0,0" if m.kind == "planar" else "0,0,0"
    rc, out = run_json(capsys, "analyze", "modes", str(CONFIGS / f"{name}.toml"), "--at", at, "--json")
    assert rc == 0 and out["model"] == "force" and out["omega"] == out["omega_force"]
    ratio = (m.end_effector_mass / (m.end_effector_mass + m.actuator_mass)) ** 0.5
    assert out["omega_force"] == pytest.approx([w * ratio for w in out["omega_paper"]], rel=1e-5)


@pytest.mark.parametrize("at", ["5,5", "0.1", "a,b"])
def test_modes_bad_position(capsys, at):
    assert main(["analyze", "modes", str(CONFIGS / "planar.toml"), "--at", at]) == 2


def test_report_writes_figures_and_table(tmp_path):
    r = subprocess.run([sys.executable, "-m", "cableloop", "analyze", "report",
                        str(CONFIGS / "paper/fig8_spatial.toml"), "--out", str(tmp_path), "--grid", "15", "--json"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for f in out["figures"]:
        assert (tmp_path / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (tmp_path / "report.md").read_text()
    assert "spatial centre omega_max" in md and "DISAGREES" in md
    assert "analysis" in r.stderr  # the progress bar
