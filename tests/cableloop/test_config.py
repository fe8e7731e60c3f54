"""Config validation: one test per kind of bad input, each naming the key."""

import json
import subprocess
import sys
import tomllib

import pytest

from cableloop.app.compose import build, load
from cableloop.config import load_config, parse_config
from cableloop.errors import ConfigError
from tests.conftest import CONFIGS, ROOT

GOOD = {
    "mechanism": {"kind": "planar", "size": 0.3, "end_effector_mass": 0.2, "actuator_mass": 0.5},
    "spring": {"preload": 20.0, "stiffness": 0.0},
}


def validate(data):
    """What every command does with a config: parse it, then build the rig (cross-section checks)."""
    return build(parse_config(data))


def cfg_with(section, key, value):
    data = json.loads(json.dumps(GOOD))
    if value is None:
        del data[section][key]
    else:
        data.setdefault(section, {})[key] = value
    return data


@pytest.mark.parametrize("path", sorted(CONFIGS.rglob("*.toml")), ids=lambda p: p.name)
def test_shipped_configs_are_valid(path):
    load(path)


@pytest.mark.parametrize("section,key,value,match", [
    ("mechanism", "colour", "red", r"mechanism\.colour: unknown key"),
    ("mechanism", "size", "big", r"mechanism\.size: expected a number"),
    ("mechanism", "kind", "hexapod", r"mechanism\.kind: expected one of"),
    ("mechanism", "size", None, r"mechanism\.size: missing"),
    ("mechanism", "size", -0.3, r"mechanism\.size: expected a positive number"),
    ("mechanism", "end_effector_mass", 0, r"mechanism\.end_effector_mass: expected a positive"),
    ("mechanism", "actuator_mass", -1.0, r"mechanism\.actuator_mass: expected a positive"),
    ("spring", "preload", True, r"spring\.preload: expected a number"),
    ("can", "bitrate", 1.5, r"can\.bitrate: expected an integer"),
    ("can", "node_ids", [1, 1], r"can\.node_ids: expected distinct"),
    ("can", "node_ids", [1, 2, 3], r"can\.node_ids: expected 2 ids"),
    ("can", "interface", "nonesuch", r"can\.interface: unknown python-can interface"),
    ("control", "cpu_dma_latency", -1, r"control\.cpu_dma_latency: expected a number >= 0"),
    ("control", "cpu_dma_latency", 0.5, r"control\.cpu_dma_latency: expected an integer"),
    ("sim", "cable_ea", -5.0, r"sim\.cable_ea: expected a positive"),
    ("sim", "physics_rate", 500.0, r"sim\.physics_rate: physics step"),
    ("sim", "faults", ["meteor"], r"sim\.faults: unknown fault 'meteor'"),
    ("sim", "faults", ["drop:rate=2"], r"rate expected in \[0, 1\]"),
    ("sim", "faults", ["burst:node=1,at=0.5,duration=0"], r"duration expected > 0 s"),
    ("sim", "faults", ["burst:node=1"], r"missing at="),
    ("mechanism", "actuator_mass", [0.5, 0.5, 0.5], r"mechanism\.actuator_mass: expected one number or 2"),
    ("mechanism", "actuator_mass", [0.5, -0.1], r"mechanism\.actuator_mass: expected a positive"),
    ("mechanism", "actuator_mass", [], r"mechanism\.actuator_mass: expected a number or a list"),
    ("spring", "preload", [20.0, "x"], r"spring\.preload: expected a number or a list"),
    ("control", "carriage_friction", [0.5], r"control\.carriage_friction: expected one number or 2"),
    ("control", "deflection_gain", [1.0, 0.0], r"control\.deflection_gain: expected a positive"),
    ("sim", "carriage_viscous", [1.0, -1.0], r"sim\.carriage_viscous: expected a number >= 0"),
    ("sim", "encoder_offset", [0.0, 0.0, 0.0], r"sim\.encoder_offset: expected one number or 2"),
    ("sim", "pulley_error_a", [[0.0, 0.0]], r"sim\.pulley_error_a: expected 2 points"),
    ("sim", "pulley_error_a", [[-0.7, -0.7], [0.0, 0.0]],
     r"sim\.pulley_error_a/pulley_error_b: the pulleys as mounted: .*reference"),
    ("sim", "cable_mode_damping", -0.1, r"sim\.cable_mode_damping: expected a number >= 0"),
])
def test_bad_values_name_the_key(section, key, value, match):
    with pytest.raises(ConfigError, match=match):
        validate(cfg_with(section, key, value))


def test_per_actuator_lists_reach_the_model():
    data = cfg_with("mechanism", "actuator_mass", [0.4, 0.6])
    data["spring"]["preload"] = [18.0, 22.0]
    rig = validate(data)
    assert rig.mech.mm_i.tolist() == [0.4, 0.6] and rig.mech.fo_i.tolist() == [18.0, 22.0]
    assert rig.mech.k_i.tolist() == [0.0, 0.0]


def test_unknown_section():
    with pytest.raises(ConfigError, match=r"\[robot\]: unknown section"):
        parse_config({**GOOD, "robot": {}})


def test_missing_section():
    with pytest.raises(ConfigError, match=r"\[spring\]: missing section"):
        parse_config({"mechanism": GOOD["mechanism"]})


def test_pulleys_not_enclosing_reference():
    data = cfg_with("mechanism", "pulleys_a", [[1.0, 1.0], [2.0, 1.0]])
    data["mechanism"]["pulleys_b"] = [[1.0, 2.0], [2.0, 2.0]]
    with pytest.raises(ConfigError, match="do not enclose the reference"):
        validate(data)


def test_pulleys_wrong_dimension():
    data = cfg_with("mechanism", "pulleys_a", [[0.3, 0.3, 0.0], [-0.3, 0.3, 0.0]])
    data["mechanism"]["pulleys_b"] = [[-0.3, -0.3], [0.3, -0.3]]
    with pytest.raises(ConfigError, match="pulleys_a: expected 2 points of 2 coordinates"):
        validate(data)


def test_explicit_pulleys_equal_builtin_square():
    data = cfg_with("mechanism", "pulleys_a", [[0.3, 0.3], [-0.3, 0.3]])
    data["mechanism"]["pulleys_b"] = [[-0.3, -0.3], [0.3, -0.3]]
    validate(data)


def test_invalid_toml(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[mechanism\nkind=")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_config(p)


def test_cli_exits_2_and_names_key(tmp_path):
    p = tmp_path / "bad.toml"
    good = tomllib.loads((CONFIGS / "planar.toml").read_text())
    good["mechanism"]["size"] = -1
    p.write_text("\n".join(f"[{s}]\n" + "\n".join(f"{k} = {json.dumps(v)}" for k, v in t.items())
                           for s, t in good.items()))
    r = subprocess.run([sys.executable, "-m", "cableloop", "analyze", "limits", str(p), "--direction",
                        "centre", "--json"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2
    assert "mechanism.size" in r.stderr
    assert json.loads(r.stdout)["exit_code"] == 2
