"""SCHED_FIFO and the kernel's RT throttling: a loop that would spin into it is refused before moving."""

import pytest

import cableloop.app.run
import cableloop.controller.timing
from cableloop.cli import main
from cableloop.controller.timing import check_rt_budget, rt_share, spin_limit
from cableloop.errors import ConfigError
from tests.conftest import CONFIGS


def test_share_read_from_the_two_sysctls(tmp_path):
    rt, per = tmp_path / "rt", tmp_path / "per"
    rt.write_text("950000\n")
    per.write_text("1000000\n")
    assert rt_share(str(rt), str(per)) == pytest.approx(0.95)
    rt.write_text("-1\n")  # throttling off
    assert rt_share(str(rt), str(per)) is None
    assert rt_share(str(tmp_path / "absent"), str(per)) is None


def test_spin_limit_is_half_a_period_less_than_the_budget():
    assert spin_limit(1e-3, 0.95) == pytest.approx(450e-6)
    assert spin_limit(2e-3, 0.8) == pytest.approx(600e-6)
    assert spin_limit(1e-3, 0.4) == 0.0  # a budget under half the period: no spinning at all


@pytest.mark.parametrize("strategy,window,field", [
    ("spin", 0.0, 'control.timing = "spin"'),
    ("sleep_spin", 0.0015, "control.spin_window = 0.0015"),  # the default window: it spins all the time
    ("sleep_spin", 451e-6, "control.spin_window = 0.000451"),
])
def test_refused_over_the_budget_naming_the_field_and_the_fix(strategy, window, field):
    with pytest.raises(ConfigError) as e:
        check_rt_budget(True, strategy, window, 1e-3, 0.95)
    msg = str(e.value)
    assert field in msg and "sched_rt_runtime_us" in msg and "spin_window <= 0.00045 s" in msg
    assert "50 ms" in msg  # what it would cost: (1 - 0.95) of each second


@pytest.mark.parametrize("realtime,strategy,window,share", [
    (True, "sleep_spin", 449e-6, 0.95),
    (True, "sleep", 0.0015, 0.95),  # never spins
    (True, "spin", 0.0, None),  # throttling off (a dedicated rig)
    (False, "spin", 0.0015, 0.95),  # SCHED_OTHER is not throttled
])
def test_allowed(realtime, strategy, window, share):
    check_rt_budget(realtime, strategy, window, 1e-3, share)


def test_run_refuses_before_the_bus_opens(capsys, monkeypatch, tmp_path):
    cfg = (CONFIGS / "planar.toml").read_text().replace("[control]", "[control]\nrealtime = true", 1)
    path = tmp_path / "rt.toml"
    path.write_text(cfg)
    monkeypatch.setattr(cableloop.controller.timing, "rt_share", lambda: 0.95)
    opened = []
    monkeypatch.setattr(cableloop.app.run, "open_link", lambda *a, **k: opened.append(a))
    monkeypatch.setattr(cableloop.app.run, "apply_realtime", lambda *a, **k: opened.append("fifo") or [])
    rc = main(["run", str(path), "--can", "virtual:nobody-here", "--periods", "1"])
    assert rc == 2 and "control.spin_window = 0.0015" in capsys.readouterr().err
    assert opened == []  # neither SCHED_FIFO nor the bus


def test_dry_run_refuses_it_too(capsys, monkeypatch, tmp_path):
    cfg = (CONFIGS / "planar.toml").read_text().replace("[control]", "[control]\nrealtime = true", 1)
    path = tmp_path / "rt.toml"
    path.write_text(cfg)
    monkeypatch.setattr(cableloop.controller.timing, "rt_share", lambda: 0.95)
    assert main(["run", str(path), "--dry-run"]) == 2
    assert "control.spin_window = 0.0015" in capsys.readouterr().err
    path.write_text(cfg.replace("realtime = true", "realtime = true\nspin_window = 0.0003", 1))
    assert main(["run", str(path), "--dry-run"]) == 0


def test_cpu_is_pinned_without_sched_fifo_too():
    # [control] cpu pins the loop whatever [control] realtime says (in a child: not this process)
    import os
    import subprocess
    import sys

    cpu = max(os.sched_getaffinity(0))
    code = ("import os; from cableloop.controller.timing import apply_realtime; "
            f"m = apply_realtime(False, {cpu}); print(sorted(os.sched_getaffinity(0)), os.sched_getscheduler(0), m)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.startswith(f"[{cpu}] {os.SCHED_OTHER} ") and "pinned to CPU" in out and "realtime = false" in out


def test_waiting_at_sched_other_escapes_the_check():
    check_rt_budget(True, "spin", 0.0, 1e-3, 0.95, wait_policy="other")


def test_pacer_drops_priority_only_around_the_wait():
    from cableloop.controller.timing import Pacer

    events: list = []
    t = [0.0]

    def clock():
        t[0] += 1e-4
        events.append(("clock", t[0]))
        return t[0]

    p = Pacer(1e-3, "spin", clock=clock, around_wait=(lambda: events.append("before"),
                                                     lambda: events.append("after")))
    p.start()
    for _ in range(3):
        events.clear()
        woke = p.wait()
        assert events[0] == "before" and events[-1] == "after"
        assert events[-2] == ("clock", woke)  # the wake-up time is taken before the policy goes back
        assert woke >= p.t0 + p.k * p.period


def test_the_real_policy_switch_in_a_child_process():
    import subprocess
    import sys

    code = """
import os
from cableloop.controller.timing import Pacer, normal_priority_wait
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
except PermissionError:
    raise SystemExit(77)
seen = []
import time
def clock():
    seen.append(os.sched_getscheduler(0))
    return time.perf_counter()
p = Pacer(1e-3, "spin", clock=clock, around_wait=normal_priority_wait(10))
p.start()
after = []
for _ in range(20):
    seen.clear()
    p.wait()
    after.append(os.sched_getscheduler(0))
    assert set(seen) == {os.SCHED_OTHER}, seen
assert set(after) == {os.SCHED_FIFO}, after
assert os.sched_getparam(0).sched_priority == 10
print("ok")
"""
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if p.returncode == 77:
        pytest.skip("SCHED_FIFO not permitted here")
    assert p.returncode == 0 and p.stdout.strip() == "ok", p.stderr


def test_nothing_to_drop_without_sched_fifo():
    import os

    from cableloop.controller.timing import normal_priority_wait

    assert os.sched_getscheduler(0) != os.SCHED_FIFO  # pytest runs at SCHED_OTHER
    assert normal_priority_wait() is None
