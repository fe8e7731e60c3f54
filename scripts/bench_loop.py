"""Real-time benchmark: the controller's loop against this machine's timing floor, same run.

Runs, one after the other, ``--seconds`` each (default 60):
1. C baseline ``clock_nanosleep(TIMER_ABSTIME)`` loop at ``[control] rate``, doing nothing;
2. C baseline spin loop, doing nothing;
3. the controller (``cableloop run``) with its ``[control] timing`` strategy (or
   ``--strategy``) against ``cableloop sim`` in another process over
   udp_multicast, inside a private network namespace (needs ``unshare -n``).
Reports period error p50/p99/p99.9/max and missed deadlines (period >
``deadline_factor``·T) for all three, the controller's per-cycle compute
(estimate + Eq. 11 + guard) percentiles, the ratio of its period-error p99 to
the better baseline's (goal ≤ 1.25), and the CPU cost of receiving a frame on
each python-can path (stock VirtualBus, LeanVirtualBus, udp_multicast).

Usage: .venv/bin/python scripts/bench_loop.py [CONFIG] [--seconds S] [--strategy sleep|sleep_spin|spin]
       [--control KEY=VALUE ...] [--json]
Timing numbers are never asserted in tests: this machine is a shared VM.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).with_name("cableloop")


def _baseline(mode: str, rate: float, seconds: float, factor: float, build: Path) -> dict:
    exe = build / "timing_baseline"
    if not exe.exists():
        cc = shutil.which("cc") or shutil.which("gcc")
        if cc is None:
            raise SystemExit("bench_loop: needs a C compiler (apt-get install gcc)")
        subprocess.run([cc, "-O2", "-Wall", "-Wextra", "-Werror", "-std=c11", "-o", str(exe),
                        str(ROOT / "scripts/c/timing_baseline.c")], check=True)
    out = subprocess.run([str(exe), mode, str(rate), str(seconds), str(factor)], check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out)


def _recv_cost(n: int = 20000) -> dict:
    """CPU µs per received frame (send + recv in this process, CPU time of the receive only)."""
    import can

    from firmware_iface.frames import make_feedback
    from firmware_iface.leanbus import LeanVirtualBus

    out = {}
    msg = make_feedback(1, 1, 0.01, 0.002)
    cases = {"virtual_stock": lambda: can.Bus(interface="virtual", channel="bench-rx"),
             "virtual_lean": lambda: LeanVirtualBus(channel="bench-rx")}
    if os.environ.get("CABLELOOP_NETNS") == "1":
        from can.interfaces.udp_multicast import UdpMulticastBus

        cases["udp_multicast"] = lambda: can.Bus(interface="udp_multicast", channel=UdpMulticastBus.DEFAULT_GROUP_IPv4,
                                                 hop_limit=0)
    for name, mk in cases.items():
        with mk() as tx, mk() as rx:
            rx_cpu = tx_cpu = 0.0
            got = 0
            for _ in range(n // 100):
                c0 = time.process_time()
                for _ in range(100):
                    tx.send(msg)
                c1 = time.process_time()
                for _ in range(100):
                    if rx.recv(timeout=0.5) is not None:
                        got += 1
                rx_cpu += time.process_time() - c1
                tx_cpu += c1 - c0
            out[name] = {"recv_cpu_us_per_frame": 1e6 * rx_cpu / max(got, 1),
                         "send_cpu_us_per_frame": 1e6 * tx_cpu / n, "frames": got}
    return out


def _controller(config: Path, seconds: float, overrides: dict[str, str], work: Path) -> dict:
    import re

    text = config.read_text()
    for key, value in overrides.items():  # [control] keys, TOML values
        text = re.sub(rf"(?m)^{re.escape(key)}\s*=.*$", "", text).replace("[control]", f"[control]\n{key} = {value}", 1)
    cfg = work / "bench.toml"
    cfg.write_text(text)
    from cableloop.config import load_config
    from mechanism.frequency import default_amplitude, direction_vector, feasible_frequency
    from mechanism.geometry import Mechanism

    c = load_config(cfg)
    mech = Mechanism.from_config(c)
    amp = 0.5 * default_amplitude(mech, "centre")
    w = 0.5 * feasible_frequency(mech, direction_vector(mech, "centre"), amp, c.control.tension_margin).omega_max
    periods = max(1, math.ceil(seconds * w / (2 * math.pi)) - 2)
    sim = subprocess.Popen([str(BIN), "sim", str(cfg), "--interface", "udp_multicast", "--mode", "realtime",
                            "--json"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        time.sleep(2.0)
        run = subprocess.run([str(BIN), "run", str(cfg), "--can", "udp_multicast", "--periods", str(periods),
                              "--ramp-periods", "1", "--json"], capture_output=True, text=True,
                             timeout=seconds * 3 + 60)
    finally:
        sim.terminate()
        sim.communicate(timeout=30)
    if not run.stdout.strip():
        raise SystemExit(f"bench_loop: cableloop run failed: {run.stderr}")
    s = json.loads(run.stdout)
    t = s["timing"]
    return {"mode": f"controller ({c.control.timing})", "cycles": s["cycles"],
            "period_error_p50_us": t["period_error_p50_us"], "period_error_p99_us": t["period_error_p99_us"],
            "period_error_p99_9_us": t["period_error_p99_9_us"], "period_error_max_us": t["period_error_max_us"],
            "deadline_misses": s["deadline_misses"], "compute_p50_us": t["compute_p50_us"],
            "compute_p99_us": t["compute_p99_us"], "compute_max_us": t["compute_max_us"],
            "estop": s["estop"], "completed": s["completed"], "late_feedback_cycles": s["late_feedback_cycles"],
            "guard": s["guard"], "planned_cycles": int(round(s["preflight"]["duration"] * c.control.rate)),
            "realtime_measures": s.get("realtime_measures")}


def _inside(a: argparse.Namespace) -> dict:
    subprocess.run(["ip", "link", "set", "lo", "up"], check=True)
    subprocess.run(["ip", "route", "add", "224.0.0.0/4", "dev", "lo"], check=True)
    os.environ["CABLELOOP_NETNS"] = "1"
    from cableloop.config import load_config

    c = load_config(a.config)
    work = Path(tempfile.mkdtemp(prefix="cableloop-bench-"))
    res = {"rate_hz": c.control.rate, "seconds": a.seconds, "deadline_factor": c.control.deadline_factor}
    print(f"bench_loop: C clock_nanosleep baseline, {a.seconds:g} s ...", file=sys.stderr)
    res["c_sleep"] = _baseline("sleep", c.control.rate, a.seconds, c.control.deadline_factor, work)
    print(f"bench_loop: C spin baseline, {a.seconds:g} s ...", file=sys.stderr)
    res["c_spin"] = _baseline("spin", c.control.rate, a.seconds, c.control.deadline_factor, work)
    print(f"bench_loop: controller vs simulator process, {a.seconds:g} s ...", file=sys.stderr)
    res["controller"] = _controller(Path(a.config), a.seconds, _overrides(a), work)
    best = min(res["c_sleep"]["period_error_p99_us"], res["c_spin"]["period_error_p99_us"])
    # A spinning C loop's p99 period error is below the clock's resolution here (~0.0 µs):
    # the ratio is taken against max(best, 1 µs) so it stays a number.
    res["best_baseline_p99_us"] = best
    res["p99_ratio_to_best_baseline"] = res["controller"]["period_error_p99_us"] / max(best, 1.0)
    print("bench_loop: receive path ...", file=sys.stderr)
    res["recv"] = _recv_cost()
    return res


def _table(r: dict) -> str:
    rows = [("C clock_nanosleep", r["c_sleep"]), ("C spin", r["c_spin"]), (r["controller"]["mode"], r["controller"])]
    out = [f"{r['rate_hz']:g} Hz, {r['seconds']:g} s each; period error |period - T| in µs; "
           f"miss = period > {r['deadline_factor']:g}·T",
           f"{'loop':28s} {'p50':>8s} {'p99':>8s} {'p99.9':>8s} {'max':>9s} {'misses':>7s}"]
    for name, x in rows:
        out.append(f"{name:28s} {x['period_error_p50_us']:8.1f} {x['period_error_p99_us']:8.1f} "
                   f"{x['period_error_p99_9_us']:8.1f} {x['period_error_max_us']:9.1f} {x['deadline_misses']:7d}")
    c = r["controller"]
    out.append(f"controller p99 / max(best baseline p99, 1 µs) = {r['p99_ratio_to_best_baseline']:.2f} (goal <= 1.25)")
    if not c["completed"]:
        out.append(f"controller run ended early: {c['cycles']} of {c['planned_cycles']} cycles "
                   f"(guard {c['guard']}, e-stop {c['estop']})")
    out.append(f"controller compute (estimate + Eq. 11 + guard): p50 {c['compute_p50_us']:.0f} µs, "
               f"p99 {c['compute_p99_us']:.0f} µs (goal <= 150), max {c['compute_max_us']:.0f} µs")
    out.append("CPU per frame (send / receive): " + ", ".join(
        f"{k} {v['send_cpu_us_per_frame']:.1f} / {v['recv_cpu_us_per_frame']:.1f} µs" for k, v in r["recv"].items()))
    return "\n".join(out)


def _overrides(a: argparse.Namespace) -> dict[str, str]:
    out = {"timing": f'"{a.strategy}"'} if a.strategy else {}
    for item in a.control:
        key, sep, value = item.partition("=")
        if not sep or not key.strip().isidentifier():
            raise SystemExit(f"bench_loop: --control {item!r}: expected KEY=VALUE (a [control] key, a TOML value)")
        out[key.strip()] = value.strip()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", nargs="?", default=str(ROOT / "configs/planar.toml"))
    ap.add_argument("--seconds", type=float, default=60.0, help="per loop (default 60)")
    ap.add_argument("--strategy", choices=("sleep", "sleep_spin", "spin"), default=None,
                    help="override [control] timing for the controller run")
    ap.add_argument("--control", action="append", default=[], metavar="KEY=VALUE",
                    help="override a [control] key for the controller run (TOML value), e.g. "
                         "--control realtime=true --control spin_window=0.0003; repeatable")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ap.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if not a.inside:
        cmd = ["unshare", "-n", sys.executable, __file__, "--inside", a.config, "--seconds", str(a.seconds)]
        cmd += ["--strategy", a.strategy] if a.strategy else []
        for item in a.control:
            cmd += ["--control", item]
        _overrides(a)  # refuse a malformed override before anything runs
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode != 0:
            raise SystemExit(f"bench_loop: {p.stderr.strip()} (the benchmark needs `unshare -n`: run as root)")
        sys.stderr.write(p.stderr)
        r = json.loads(p.stdout)
        print(json.dumps(r) if a.json else _table(r))
        return
    print(json.dumps(_inside(a)))


if __name__ == "__main__":
    main()
