"""The suite's gate (``CABLELOOP_TEST_GATE``, tests/_gate.py): collected at once, the first test
only after the gate file says ``go``; ``stop`` ends the session with no test run."""

from __future__ import annotations

import threading
import time

import pytest

from tests.conftest import ROOT

INNER = """
import time
from pathlib import Path

def test_records_when_it_ran():
    Path("ran_at").write_text(repr(time.time()))
"""


def _setup(pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch) -> None:
    pytester.makeconftest(f"import sys\nsys.path.insert(0, {str(ROOT)!r})\n"
                          "from tests._gate import pytest_collection_finish  # noqa: F401\n")
    pytester.makepyfile(test_inner=INNER)
    monkeypatch.setenv("CABLELOOP_TEST_GATE", str(pytester.path / "gate"))


def test_the_first_test_waits_for_go(pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch) -> None:
    _setup(pytester, monkeypatch)
    opened: list[float] = []

    def open_gate() -> None:
        time.sleep(2.0)
        opened.append(time.time())
        (pytester.path / "gate").write_text("go\n")

    t = threading.Thread(target=open_gate)
    t.start()
    r = pytester.runpytest_subprocess("-p", "no:cacheprovider")
    t.join()
    r.assert_outcomes(passed=1)
    ran_at = float((pytester.path / "ran_at").read_text())
    assert ran_at >= opened[0], (ran_at, opened)
    assert "for " + str(pytester.path / "gate") + ": go" in r.stderr.str()


def test_stop_ends_the_session_before_its_first_test(pytester: pytest.Pytester,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    _setup(pytester, monkeypatch)
    (pytester.path / "gate").write_text("stop\n")
    r = pytester.runpytest_subprocess("-p", "no:cacheprovider")
    assert r.ret == pytest.ExitCode.INTERRUPTED
    assert not (pytester.path / "ran_at").exists()
    assert "says 'stop'" in r.stdout.str() + r.stderr.str()


def test_without_the_variable_nothing_waits(pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch) -> None:
    _setup(pytester, monkeypatch)
    monkeypatch.delenv("CABLELOOP_TEST_GATE")
    r = pytester.runpytest_subprocess("-p", "no:cacheprovider")
    r.assert_outcomes(passed=1)
