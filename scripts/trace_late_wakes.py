"""Why did the controller wake late? A kernel trace of its CPU against its per-cycle log.

Runs one two-process round as ``scripts/bench_loop.py`` does (``cableloop sim`` and
``cableloop run --timing-log`` over udp_multicast in a private network namespace, the
controller on ``--cpu`` with SCHED_FIFO, the simulator on the other CPUs) while ftrace
records that CPU's task switches, wake-ups, interrupts, softirqs and hrtimer expiries on
CLOCK_MONOTONIC, the controller's clock. Every wake-up later than ``--late`` µs after its
grid deadline ``(k + grid_phase)·T`` is then classified: **guest events** (the guest kernel
ran something on that CPU between 100 µs before the deadline and the wake-up: which) or
**none** (nothing ran in the guest: the virtual CPU itself was not running, i.e. the host
preempted it, which no measure inside the guest can prevent).

Usage: .venv/bin/python scripts/trace_late_wakes.py [CONFIG] [--seconds S] [--cpu N] [--late US] [--json]
Needs root and tracefs (mounted at /sys/kernel/tracing if it is not).
"""

from __future__ import annotations

import argparse
import bisect
import json
import math
import os
import re
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_loop  # noqa: E402  (same directory: the two-process round)

TRACEFS = Path("/sys/kernel/tracing")
EVENTS = ("sched/sched_switch", "sched/sched_wakeup", "irq/irq_handler_entry", "irq/softirq_entry",
          "irq_vectors/local_timer_entry", "irq_vectors/call_function_entry",
          "irq_vectors/call_function_single_entry", "irq_vectors/reschedule_entry", "timer/hrtimer_expire_entry")
LINE = re.compile(r"^\s*(?P<task>.+?)-(?P<pid>\d+)\s+\[(?P<cpu>\d+)\]\s+\S+\s+(?P<t>[\d.]+):\s+(?P<ev>\w+):\s*(?P<rest>.*)$")  # noqa: E501


def _w(name: str, value: str) -> None:
    (TRACEFS / name).write_text(value)


def _trace_start(cpu: int) -> dict[str, str]:
    if not (TRACEFS / "trace").exists():
        subprocess.run(["mount", "-t", "tracefs", "nodev", str(TRACEFS)], check=True)
    saved = {k: (TRACEFS / k).read_text().strip() for k in ("tracing_cpumask", "buffer_size_kb")}
    saved["trace_clock"] = re.search(r"\[(\w+)\]", (TRACEFS / "trace_clock").read_text()).group(1)
    _w("tracing_on", "0")
    _w("trace_clock", "mono")  # CLOCK_MONOTONIC: time.perf_counter's clock on Linux
    _w("tracing_cpumask", format(1 << cpu, "x"))
    _w("buffer_size_kb", "98304")
    _w("trace", "")
    for e in EVENTS:
        _w(f"events/{e}/enable", "1")
    _w("tracing_on", "1")
    return saved


def _trace_stop(saved: dict[str, str]) -> str:
    _w("tracing_on", "0")
    text = (TRACEFS / "trace").read_text()
    for e in EVENTS:
        _w(f"events/{e}/enable", "0")
    _w("trace", "")
    for k, v in saved.items():
        _w(k, v)
    return text


def classify(starts: np.ndarray, T: float, phase: float, trace: str, late_us: float, skip_s: float = 1.0) -> dict:
    """Late wake-ups (> late_us after their grid deadline) with and without guest events."""
    ev = sorted((float(m["t"]), m["ev"], m["task"], m["rest"]) for m in map(LINE.match, trace.splitlines()) if m)
    ts = [e[0] for e in ev]
    deadline = (np.floor(starts / T - phase) + phase) * T
    late = starts - deadline
    idx = [k for k in np.nonzero(late * 1e6 > late_us)[0] if starts[k] > starts[0] + skip_s]
    kinds: Counter = Counter()
    none = 0
    for k in idx:
        window = ev[bisect.bisect_left(ts, deadline[k] - 100e-6): bisect.bisect_right(ts, starts[k])]
        if not window:
            none += 1
        for e in {(e[1], e[3].split()[0] if e[1] in ("softirq_entry", "irq_handler_entry") else "") for e in window}:
            kinds[" ".join(x for x in e if x)] += 1
    lat = late[idx] * 1e6 if idx else np.zeros(0)
    return {"cycles": int(len(starts)), "trace_events": len(ev), "late_wakes": len(idx), "with_no_guest_event": none,
            "late_p50_us": float(np.median(lat)) if len(lat) else math.nan,
            "events_near_late_wakes": dict(kinds.most_common(12))}


def _inside(a: argparse.Namespace) -> dict:
    subprocess.run(["ip", "link", "set", "lo", "up"], check=True)
    subprocess.run(["ip", "route", "add", "224.0.0.0/4", "dev", "lo"], check=True)
    from cableloop.config import load_config

    work = Path(tempfile.mkdtemp(prefix="cableloop-trace-"))
    overrides = {"cpu": str(a.cpu), "realtime": "true", "spin_window": "0.0003"}  # under the RT throttling
    overrides.update(bench_loop._overrides(a))
    cfg_path = bench_loop._write_config(Path(a.config), overrides, work)
    c = load_config(cfg_path)
    sim_cpus = (set(os.sched_getaffinity(0)) - {a.cpu}) or None
    saved = _trace_start(a.cpu)
    try:
        run = bench_loop._controller(cfg_path, c, a.seconds, work, "trace", sim_cpus)
    finally:
        trace = _trace_stop(saved)
    out = classify(run["starts"], 1.0 / c.control.rate, c.control.grid_phase, trace, a.late)
    out.update({"cpu": a.cpu, "seconds": a.seconds, "late_threshold_us": a.late,
                "completed": run["summary"]["completed"], "estop": run["summary"]["estop"]})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", nargs="?", default=str(bench_loop.ROOT / "configs/planar.toml"))
    ap.add_argument("--seconds", type=float, default=30.0, help="length of the run (default 30)")
    ap.add_argument("--cpu", type=int, default=1, help="the controller's CPU, traced (default 1)")
    ap.add_argument("--late", type=float, default=5.0, help="µs after the deadline that count as late (default 5)")
    ap.add_argument("--control", action="append", default=[], metavar="KEY=VALUE",
                    help="override a [control] key (TOML value), e.g. --control cpu_dma_latency=0; repeatable")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ap.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.inside:
        print(json.dumps(_inside(a)))
        return
    if a.cpu not in os.sched_getaffinity(0) or not a.seconds >= 3.0:
        raise SystemExit(f"trace_late_wakes: --cpu {a.cpu} must be one of {sorted(os.sched_getaffinity(0))}, "
                         f"--seconds >= 3 (got {a.seconds:g})")
    cmd = ["unshare", "-n", sys.executable, __file__, "--inside", a.config, "--seconds", str(a.seconds),
           "--cpu", str(a.cpu), "--late", str(a.late)]
    for item in a.control:
        cmd += ["--control", item]
    bench_loop._overrides(a)  # refuse a malformed override before anything runs
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"trace_late_wakes: {p.stderr.strip()[-2000:]} (needs root: unshare -n, tracefs)")
    r = json.loads(p.stdout)
    if a.json:
        print(json.dumps(r))
        return
    print(f"{r['cycles']} cycles on CPU {r['cpu']}, {r['trace_events']} kernel events traced; "
          f"{r['late_wakes']} wake-ups more than {r['late_threshold_us']:g} µs late (p50 {r['late_p50_us']:.1f} µs)")
    print(f"  with no guest kernel event on that CPU (the host did not run the vCPU): {r['with_no_guest_event']}")
    for k, v in r["events_near_late_wakes"].items():
        print(f"  {v:5d} × {k}")


if __name__ == "__main__":
    main()
