"""The pytest plugin users' CI loads (entry point pytest11): its fixtures run real HIL sessions
inside a test suite of their own (pytester), report real outcomes, and skip or fail on vcan."""

from __future__ import annotations

from tests.conftest import CONFIGS

PLANAR = str(CONFIGS / "planar.toml")


def test_the_plugin_is_registered_as_an_entry_point():
    from importlib.metadata import entry_points

    eps = {e.name: e.value for e in entry_points(group="pytest11")}
    assert eps.get("cableloop") == "cableloop.app.pytest_plugin"


def test_a_users_suite_runs_hil_sessions_and_sees_their_outcomes(pytester, tmp_path):
    """A passing session, a session on a mismatched plant from the command-line option (worse
    tracking than the nominal one, measured inside the user's test), and a broken cable whose
    e-stop fails the user's assertion: the fixture hides nothing."""
    truth = tmp_path / "truth.toml"
    truth.write_text("[mechanism]\nend_effector_mass = 0.3\n[sim]\ncarriage_friction = 1.8\n")
    pytester.makepyfile(f"""
        import json, pathlib
        OUT = pathlib.Path({str(tmp_path)!r})

        def test_nominal(cableloop_hil):
            r = cableloop_hil({PLANAR!r}, plant=OUT / "none.toml", periods=1, ramp_periods=1)
            s = r.summary
            assert s["completed"] and s["slack_events"] == 0 and s["estop"] is None
            (OUT / "nominal.json").write_text(json.dumps(s["tracking_rms_rel"]))

        def test_default_plant(cableloop_hil):
            s = cableloop_hil({PLANAR!r}, periods=1, ramp_periods=1).summary
            assert s["completed"]
            (OUT / "mismatch.json").write_text(json.dumps(s["tracking_rms_rel"]))

        def test_broken_cable(cableloop_hil):
            s = cableloop_hil({PLANAR!r}, faults=("break:cable=a1,at=1.0",), periods=2, ramp_periods=1).summary
            assert s["completed"], s["estop"]["reason"]
    """)
    (tmp_path / "none.toml").write_text("")
    res = pytester.runpytest_subprocess("-p", "no:cacheprovider", f"--cableloop-plant={truth}", "-q")
    res.assert_outcomes(passed=2, failed=1)
    res.stdout.fnmatch_lines(["*test_broken_cable*", "*innovation*"])
    import json

    nominal = json.loads((tmp_path / "nominal.json").read_text())["truth"]
    mismatch = json.loads((tmp_path / "mismatch.json").read_text())["truth"]
    assert mismatch > 10 * nominal, (nominal, mismatch)


def test_vcan_fixture_skips_or_fails_where_there_is_no_channel(pytester):
    pytester.makepyfile("""
        def test_bus(cableloop_vcan):
            assert cableloop_vcan
    """)
    res = pytester.runpytest_subprocess("-p", "no:cacheprovider", "--cableloop-vcan=cableloop-none0", "-q")
    res.assert_outcomes(skipped=1)
    res = pytester.runpytest_subprocess("-p", "no:cacheprovider", "--cableloop-vcan=cableloop-none0",
                                        "--cableloop-require-vcan", "-q")
    res.assert_outcomes(errors=1)  # a fixture that fails is the test's set-up error
    res.stdout.fnmatch_lines(["*no SocketCAN channel 'cableloop-none0' up*"])


def test_unknown_trajectory_option_is_named(pytester):
    pytester.makepyfile(f"""
        import pytest

        def test_typo(cableloop_hil):
            with pytest.raises(TypeError, match="unknown trajectory option 'omgea'"):
                cableloop_hil({PLANAR!r}, omgea=3.0)
    """)
    pytester.runpytest_subprocess("-p", "no:cacheprovider", "-q").assert_outcomes(passed=1)


def test_node_impl_option_runs_the_c_node_logic(pytester):
    """``--cableloop-node-impl c``: the sessions' nodes are the firmware's C logic (a test may still
    name its own), and the run is the one the Python nodes give."""
    pytester.makepyfile(f"""
        def test_c(cableloop_hil):
            r = cableloop_hil({PLANAR!r}, periods=1, ramp_periods=1)
            py = cableloop_hil({PLANAR!r}, periods=1, ramp_periods=1, node_impl="python")
            assert r.summary["sim"]["node_impl"] == "c" and py.summary["sim"]["node_impl"] == "python"
            assert r.summary["tracking_rms"] == py.summary["tracking_rms"]
    """)
    res = pytester.runpytest_subprocess("-p", "no:cacheprovider", "--cableloop-node-impl=c", "-q")
    res.assert_outcomes(passed=1)
