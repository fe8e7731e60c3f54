#!/usr/bin/env python3
"""Mutation check of the safety code: each mutant weakens one check, the tests that guard it
must fail. Prints one line per mutant (killed/SURVIVED) and, with --json, a summary object.

    .venv/bin/python scripts/mutate_safety.py [--json] [--only NAME ...]

Every mutant runs with a fresh NUMBA_CACHE_DIR (the compiled kernels must see the change) and
the file is restored afterwards, whatever happens. Exit 1 if a mutant survives.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Mutant:
    name: str
    path: str
    old: str
    new: str
    tests: tuple[str, ...]


T = "tests/"
MUTANTS = (
    Mutant("gate never refuses", "controller/estimator.py", "        if d2 <= gate:", "        if True:",
           (T + "controller/test_innovation.py::test_one_implausible_frame_is_refused_not_fused",)),
    Mutant("innovation persistence ignored", "controller/loop.py", "            if self._gated_run[k] >= limit:",
           "            if self._gated_run[k] >= 100 * limit:", (T + "controller/test_innovation.py",)),
    Mutant("no category-1 stops", "controller/loop.py", "        if stop.category == 0:\n", "        if True:\n",
           (T + "controller/test_innovation.py", T + "controller/test_controlled_stop.py")),
    Mutant("run-down ignores Eq. 10", "controller/loop.py",
           "                x = max(x, want * (t0_i - margin) / (t0_i - tw_i))", "                pass",
           (T + "controller/test_controlled_stop.py",)),
    Mutant("run-down with a step", "controller/loop.py", "        jerk = c.guard_decel / c.guard_ramp",
           "        jerk = 1e12", (T + "controller/test_controlled_stop.py",)),
    Mutant("gated node fused in its stop", "controller/loop.py", "                valid[k] = False",
           "                pass", (T + "controller/test_innovation.py",)),
    Mutant("nodes stop dead", "hil_sim/plant.py", "            finite = entering & np.isfinite(dec)",
           "            finite = entering & False", (T + "hil_sim/test_safe_state.py",)),
    Mutant("pre-flight margin ignored", "controller/preflight.py", "    if fmin < ctl.tension_margin:",
           "    if fmin < 0.0:", (T + "controller/test_safety_thresholds.py",)),
    Mutant("ESTOP sent once", "firmware_iface/master.py", "        for _ in range(repeats):",
           "        for _ in range(1):", (T + "firmware_iface/test_node_rules.py",)),
    Mutant("heartbeat check off", "controller/loop.py", "                if stale:", "                if False:",
           (T + "controller/test_safety_thresholds.py",)),
    Mutant("feedback timeout weakened", "controller/loop.py",
           "        if max(self.missing.values()) >= c.feedback_timeout_cycles:",
           "        if max(self.missing.values()) >= c.feedback_timeout_cycles + 5:",
           (T + "controller/test_safety_thresholds.py",)),
    Mutant("E2E limit weakened", "controller/loop.py", "self._e2e.expire(self.cycles) > c.e2e_error_limit:",
           "self._e2e.expire(self.cycles) > 2 * c.e2e_error_limit:", (T + "controller/test_safety_thresholds.py",)),
    Mutant("stale counters accepted", "firmware_iface/e2e.py", "        if gap <= MAX_COUNTER_GAP or",
           "        if gap <= 15 or", (T + "firmware_iface/test_node_rules.py",)),
    Mutant("section 5 on half the path", "mechanism/frequency.py", "    s = np.linspace(-1.0, 1.0, grid)",
           "    s = np.linspace(0.0, 1.0, grid)", (T + "mechanism/test_feasible_full_path.py",)),
    Mutant("in-flight stroke check off", "controller/loop.py",
           "            if ok and abs(lm_list[k]) > c.stroke_limit:", "            if False:",
           (T + "controller/test_supervision.py::test_the_in_flight_stroke_limit_stops_a_runaway_carriage",)),
    Mutant("node leaving ENABLED unseen", "controller/loop.py", "                if expect:",
           "                if False:", (T + "controller/test_supervision.py",)),
    Mutant("bus errors as lifetime totals", "firmware_iface/master.py",
           "        while recent and recent[0] <= now - self.bus_error_window:",
           "        while False:", (T + "firmware_iface/test_bus.py",)),
    Mutant("enable never retried", "controller/session.py", "            if cycles % retry == 0:",
           "            if False:", (T + "controller/test_supervision.py",)),
    Mutant("a cleared node re-enabled", "controller/session.py",
           "        driver.idle(ctrl, lambda: m.all_in(State.FAULT), 0.2)\n    except CableloopError:",
           "        driver.idle(ctrl, lambda: m.all_in(State.FAULT), 0.2)\n        m.enable()\n"
           "    except CableloopError:", (T + "firmware_iface/test_can_nodes.py",)),
)


def run(m: Mutant, python: str) -> tuple[bool, float]:
    """(killed, seconds): apply ``m``, run its tests, restore the file."""
    f = ROOT / m.path
    text = f.read_text()
    if text.count(m.old) != 1:
        raise SystemExit(f"mutant {m.name!r}: the original text occurs {text.count(m.old)} times in {m.path}")
    t0 = time.monotonic()
    try:
        f.write_text(text.replace(m.old, m.new))
        with tempfile.TemporaryDirectory(prefix="mutant-numba-") as cache:
            env = {**os.environ, "NUMBA_CACHE_DIR": cache, "PYTHONDONTWRITEBYTECODE": "1"}
            r = subprocess.run([python, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *m.tests], cwd=ROOT,
                               env=env, capture_output=True, text=True, timeout=1800)
    finally:
        f.write_text(text)
    return r.returncode != 0, time.monotonic() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--only", nargs="+", default=None, metavar="NAME", help="mutants whose name contains NAME")
    args = ap.parse_args(argv)
    chosen = [m for m in MUTANTS if not args.only or any(o in m.name for o in args.only)]
    results = []
    for k, m in enumerate(chosen, 1):
        killed, secs = run(m, sys.executable)
        results.append({"mutant": m.name, "file": m.path, "killed": killed, "seconds": round(secs, 1)})
        print(f"[{k}/{len(chosen)}] {'killed  ' if killed else 'SURVIVED'} {m.name} ({m.path}, {secs:.0f} s)",
              file=sys.stderr, flush=True)
    survivors = [r["mutant"] for r in results if not r["killed"]]
    if args.json:
        print(json.dumps({"mutants": results, "survivors": survivors}))
    return 1 if survivors else 0


if __name__ == "__main__":
    sys.exit(main())
