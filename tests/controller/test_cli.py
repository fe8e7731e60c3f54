"""`cableloop hil` / `cableloop run`: JSON contract, exit codes, CAN log, bad input."""

import json

import pytest

from cableloop.cli import main
from cableloop.controller.summary import SUMMARY_KEYS
from cableloop.firmware_iface.canlog import read_log
from cableloop.firmware_iface.codec import CMD_ID, FB_BASE
from tests.conftest import CONFIGS


def test_hil_json_has_the_contract_and_writes_a_can_log(capsys, tmp_path):
    log = tmp_path / "run.log"
    png = tmp_path / "run.png"
    rc = main(["hil", str(CONFIGS / "planar.toml"), "--periods", "1", "--ramp-periods", "1", "--json",
               "--can-log", str(log), "--plot", str(png)])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0, out
    for k in SUMMARY_KEYS:
        assert k in out, k
    assert out["estop"] is None and out["cycles"] > 500
    frames = read_log(log)
    cmds = [f for f in frames if f.arbitration_id == CMD_ID]
    fbs = [f for f in frames if FB_BASE < f.arbitration_id <= FB_BASE + 2]
    assert len(cmds) == out["cycles"]  # one SYNC per cycle, every one logged
    assert len(fbs) == 2 * len(cmds)  # and both nodes' answers
    assert png.stat().st_size > 10_000


def test_refused_trajectory_exits_3_with_the_limit(capsys):
    rc = main(["hil", str(CONFIGS / "spatial.toml"), "--omega", "60", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 3 and "omega_max = 26.82 rad/s" in out["error"]


def test_guard_stop_exit_code_6(capsys):
    """Just above ω_max (21.1 rad/s) with --force: the guard runs the plan down before any cable
    goes slack, and the run ends disabled, exit 6."""
    rc = main(["hil", str(CONFIGS / "planar.toml"), "--omega", "22.5", "--periods", "2", "--force", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 6 and out["guard"]["stopped"] and out["estop"] is None and out["slack_events"] == 0


def test_slack_cables_the_model_cannot_explain_end_in_a_named_controlled_stop(capsys):
    """Far above ω_max the cables go slack before the guard can act; the readings of every node
    then fail the innovation gate: nothing left to steer by, an ESTOP at once named `innovation`,
    exit 5."""
    rc = main(["hil", str(CONFIGS / "planar.toml"), "--omega", "30", "--periods", "1", "--force", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 5 and out["slack_events"] > 0 and out["guard"]["tripped_at"] is not None
    assert out["estop"]["reason"] == "innovation" and "every node" in out["estop"]["detail"]
    assert out["estop"]["category"] == 0


def test_estop_exit_code_5_names_the_reason(capsys):
    rc = main(["hil", str(CONFIGS / "planar.toml"), "--periods", "2", "--fault", "silent:node=1,at=0.8"])
    cap = capsys.readouterr()
    assert rc == 5 and "feedback_timeout" in cap.err and "node 1" in cap.err


def test_dry_run_prints_the_preflight(capsys):
    assert main(["hil", str(CONFIGS / "spatial.toml"), "--direction", "diagonal", "--dry-run", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["ok"] and rep["omega_max"] > 0 and rep["min_cable_force"] > 0.5


@pytest.mark.parametrize("args,match", [
    (["--to", "0.1"], "--to: expected 2 coordinates"),
    (["--to", "0.1,0", "--csv", "x.csv"], "give one of"),
    (["--omega", "-3"], "--omega"),
    (["--csv", "/nonexistent.csv"], "--csv /nonexistent.csv: cannot read"),
    (["--duration", "-1"], "--duration"),
    (["--fault", "melt:node=1"], "melt"),
    (["--fault", "corrupt:rate=0.1,dir=sideways"], "dir expected one of both, to_nodes, from_nodes"),
])
def test_bad_trajectory_options_exit_2_naming_the_option(capsys, args, match):
    rc = main(["hil", str(CONFIGS / "planar.toml"), *args])
    assert rc == 2
    assert match in capsys.readouterr().err


def test_run_without_nodes_refuses_before_moving(capsys):
    # nobody on this private virtual channel: the nodes never become READY
    rc = main(["run", str(CONFIGS / "planar.toml"), "--can", "virtual:nobody-here", "--periods", "1"])
    assert rc == 4 and "not READY" in capsys.readouterr().err


def test_startup_is_the_process_age_at_the_first_cycle():
    """``startup_s`` against the parent's own clock: between 0 and the process's whole wall time
    less its loop; under a run started 0.3 s later than the parent's stamp it grows by that."""
    import subprocess
    import sys
    import time

    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-c", "import time; time.sleep(0.3); from cableloop.cli import main; "
                        f"raise SystemExit(main(['hil', {str(CONFIGS / 'planar.toml')!r}, '--periods', '1', "
                        "'--ramp-periods', '1', '--omega', '10', '--json']))"],
                       capture_output=True, text=True, timeout=600)
    whole = time.monotonic() - t0
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout)
    assert 0.3 < out["startup_s"] < whole - out["wall_s"], (out["startup_s"], whole, out["wall_s"])
