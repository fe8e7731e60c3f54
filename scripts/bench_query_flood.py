"""A status-query flood against a real-time controller: deadline misses and compute with and without.

Inside a private network namespace (``unshare -n``: udp_multicast CAN and zenoh on its loopback),
a zenoh router, ``cableloop sim --mode realtime`` and ``cableloop run`` publishing telemetry
through the router; in the flood rounds another process sends ``--rate`` status queries per
second (default 3,000) for the whole run. Quiet and flood rounds alternate (``--rounds`` each),
so the VM's drifting noise falls on both. Reports per condition: deadline misses (period >
``deadline_factor``·T), period error and per-cycle compute percentiles (µs, from the run's
``--timing-log``), and the queries asked and answered. The controller runs with the settings of
the real-time benchmark (``RT_CONTROL``, or ``--control KEY=VALUE``): alone on its CPU, the
simulator, router and flooder on the others.

Usage: .venv/bin/python scripts/bench_query_flood.py [CONFIG] [--seconds S] [--rounds R] [--rate Q] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
BIN = Path(sys.executable).with_name("cableloop")
sys.path.insert(0, str(HERE))

from bench_loop import _overrides, _pin, _timing_log, _write_config, period_stats  # noqa: E402

RT_CONTROL = ("cpu=1", "realtime=true", "spin_window=0.0003", "cpu_dma_latency=0")
"""the real-time settings of docs/benchmarks/realtime.md (the controller alone on CPU 1)"""

FLOODER = HERE / "query_flooder.py"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _us(x: np.ndarray) -> dict:
    q = np.percentile(np.asarray(x) * 1e6, [50, 99, 99.9])
    return {"p50": float(q[0]), "p99": float(q[1]), "p99_9": float(q[2]), "max": float(np.max(x) * 1e6)}


def _round(cfg_path: Path, c, seconds: float, port: int, flood_rate: float | None, work: Path, tag: str,
           others: set[int] | None) -> dict:
    log = work / f"timing-{tag}.csv"
    periods = max(2, int(seconds * 10.0 / (2 * np.pi)))
    sim = subprocess.Popen([str(BIN), "sim", str(cfg_path), "--interface", "udp_multicast", "--mode", "realtime"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, preexec_fn=_pin(others))
    flood = None
    try:
        time.sleep(2.0)
        if flood_rate:
            flood = subprocess.Popen([sys.executable, str(FLOODER), str(port), str(seconds + 8), str(flood_rate),
                                      "cableloop/bench/status"], stdout=subprocess.PIPE, text=True,
                                     preexec_fn=_pin(others))
        run = subprocess.run([str(BIN), "run", str(cfg_path), "--can", "udp_multicast", "--direction", "centre",
                              "--amplitude", "0.05", "--omega", "10", "--periods", str(periods), "--ramp-periods", "1",
                              "--json", "--timing-log", str(log), "--zenoh-connect", f"tcp/127.0.0.1:{port}",
                              "--zenoh-mode", "client", "--robot", "bench"],
                             capture_output=True, text=True, timeout=seconds * 4 + 120)
    finally:
        sim.terminate()
        sim.wait(timeout=30)
    q = json.loads(flood.communicate(timeout=60)[0]) if flood is not None else None
    if q is not None:
        q.pop("cycles")
    if not run.stdout.strip():
        raise SystemExit(f"bench_query_flood: cableloop run failed: {run.stderr[-2000:]}")
    s = json.loads(run.stdout)
    col = _timing_log(log)
    T = 1.0 / c.control.rate
    return {"summary": {k: s.get(k) for k in ("completed", "estop", "deadline_misses", "cycles")},
            "telemetry": s.get("telemetry"), "periods": col["period_s"], "computes": col["compute_s"],
            "queries": q, "T": T, "factor": c.control.deadline_factor}


def _lockstep(a: argparse.Namespace) -> dict:
    """The same comparison on a lockstep ``cableloop hil`` (no deadlines: the flood's cost to the
    controller's per-cycle compute and to the run's wall time), quiet and flood interleaved."""
    port = _free_port()
    router = subprocess.Popen([str(BIN), "router", "--listen", f"tcp/127.0.0.1:{port}"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    out: dict = {"config": str(a.config), "flood_rate": a.rate, "rounds": a.rounds, "mode": "lockstep",
                 "quiet": [], "flood": []}
    try:
        time.sleep(1.0)
        for r in range(a.rounds):
            for cond in ("quiet", "flood"):
                print(f"  round {r + 1}/{a.rounds} {cond} (lockstep)", file=sys.stderr, flush=True)
                flood = None
                if cond == "flood":
                    flood = subprocess.Popen([sys.executable, str(FLOODER), str(port), str(a.seconds / a.rounds + 30),
                                              str(a.rate), "cableloop/bench/status"], stdout=subprocess.PIPE,
                                             text=True)
                    time.sleep(1.0)
                h = subprocess.run([str(BIN), "hil", str(a.config), "--periods", str(int(a.seconds / a.rounds * 10
                                                                                      / (2 * np.pi))),
                                    "--json", "--zenoh-connect", f"tcp/127.0.0.1:{port}", "--zenoh-mode", "client",
                                    "--robot", "bench"], capture_output=True, text=True, timeout=900)
                if flood is not None:
                    flood.terminate()
                    flood.communicate(timeout=60)
                s = json.loads(h.stdout)
                out[cond].append({k: s.get(k) for k in ("compute_p99_us", "real_time_factor", "wall_s", "completed")}
                                 | {"queries_answered": (s.get("telemetry") or {}).get("queries_answered")})
    finally:
        router.terminate()
        router.wait(timeout=30)
    return out


def _inside(a: argparse.Namespace) -> dict:
    from cableloop.config import load_config

    subprocess.run(["ip", "link", "set", "lo", "up"], check=True)
    subprocess.run(["ip", "route", "add", "224.0.0.0/4", "dev", "lo"], check=True)
    os.environ["CABLELOOP_NETNS"] = "1"
    work = Path(tempfile.mkdtemp(prefix="cableloop-flood-"))
    cfg_path = _write_config(Path(a.config), _overrides(a), work)
    c = load_config(cfg_path)
    cpus = set(os.sched_getaffinity(0))
    others = (cpus - {c.control.cpu}) or None if c.control.cpu is not None else None
    port = _free_port()
    router = subprocess.Popen([str(BIN), "router", "--listen", f"tcp/127.0.0.1:{port}"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, preexec_fn=_pin(others))
    rows: dict[str, list[dict]] = {"quiet": [], "flood": []}
    try:
        time.sleep(1.0)
        for r in range(a.rounds):
            for cond in ("quiet", "flood"):
                print(f"  round {r + 1}/{a.rounds} {cond}", file=sys.stderr, flush=True)
                rows[cond].append(_round(cfg_path, c, a.seconds / a.rounds, port, a.rate if cond == "flood" else None,
                                         work, f"{cond}{r}", others))
    finally:
        router.terminate()
        router.wait(timeout=30)
        shutil.rmtree(work, ignore_errors=True)
    out: dict = {"config": str(a.config), "rate_hz": c.control.rate, "flood_rate": a.rate, "rounds": a.rounds,
                 "control": list(a.control)}
    for cond, rs in rows.items():
        periods = np.concatenate([x["periods"] for x in rs])
        ps = period_stats(periods, rs[0]["T"], rs[0]["factor"])
        out[cond] = {"cycles": ps["cycles"], "deadline_misses": ps["deadline_misses"],
                     "deadline_misses_per_round": [int(x["summary"]["deadline_misses"] or 0) for x in rs],
                     "period_error_us": {k: ps[f"period_error_{k}_us"] for k in ("p50", "p99", "p99_9", "max")},
                     "compute_us": _us(np.concatenate([x["computes"] for x in rs])),
                     "completed": all(x["summary"]["completed"] for x in rs),
                     "estops": [x["summary"]["estop"] for x in rs if x["summary"]["estop"]],
                     "queries": [x["queries"] for x in rs if x["queries"]],
                     "queries_answered": [((x["telemetry"] or {}).get("queries_answered")) for x in rs]}
    return out


def _table(r: dict) -> str:
    lines = [f"{r['config']} at {r['rate_hz']:g} Hz, {r['rounds']} rounds each, flood {r['flood_rate']:g} queries/s",
             f"{'':8} {'cycles':>7} {'misses':>7} {'period err p99':>15} {'compute p50':>12} {'p99':>8} "
             f"{'p99.9':>8} {'max':>8}"]
    for cond in ("quiet", "flood"):
        x = r[cond]
        cu, pe = x["compute_us"], x["period_error_us"]
        lines.append(f"{cond:8} {x['cycles']:7d} {x['deadline_misses']:7d} {pe['p99']:13.1f}µs {cu['p50']:10.1f}µs "
                     f"{cu['p99']:6.1f}µs {cu['p99_9']:6.1f}µs {cu['max']:6.0f}µs")
    qs = r["flood"]["queries"]
    if qs:
        asked, answered = sum(q["asked"] for q in qs), sum(q["answered"] for q in qs)
        lines.append(f"flood: {asked} queries asked ({np.mean([q['rate'] for q in qs]):.0f}/s), {answered} answered "
                     f"(the robot's count per round: {r['flood']['queries_answered']})")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", nargs="?", default=str(ROOT / "configs/planar.toml"))
    ap.add_argument("--seconds", type=float, default=40.0, help="per condition, all rounds together (default 40)")
    ap.add_argument("--rounds", type=int, default=2, help="rounds per condition, interleaved (default 2)")
    ap.add_argument("--rate", type=float, default=3000.0, help="queries per second in the flood (default 3000)")
    ap.add_argument("--control", action="append", default=None, metavar="KEY=VALUE",
                    help=f"[control] overrides (default: {' '.join(RT_CONTROL)})")
    ap.add_argument("--lockstep", action="store_true",
                    help="compare on a lockstep `cableloop hil` instead (compute and wall time; no deadlines, no "
                         "network namespace needed)")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ap.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    a.strategy = None
    a.control = list(RT_CONTROL) if a.control is None else a.control
    if a.rounds < 1 or a.seconds / a.rounds < 4 or not a.rate > 0:
        ap.error("expected --rounds >= 1, --seconds/--rounds >= 4, --rate > 0")
    if a.lockstep:
        r = _lockstep(a)
        def row(x: dict) -> str:
            return (f"compute p99 {x['compute_p99_us']:.0f} µs, {x['real_time_factor']:.2f}x real time, "
                    f"answered {x['queries_answered']}")

        print(json.dumps(r) if a.json else "\n".join(
            f"{cond:6} " + " | ".join(row(x) for x in r[cond]) for cond in ("quiet", "flood")))
        return
    if not a.inside:
        cmd = ["unshare", "-n", sys.executable, __file__, "--inside", a.config, "--seconds", str(a.seconds),
               "--rounds", str(a.rounds), "--rate", str(a.rate)]
        for item in a.control:
            cmd += ["--control", item]
        p = subprocess.run(cmd, stdout=subprocess.PIPE, text=True)
        if p.returncode != 0:
            raise SystemExit(f"bench_query_flood: failed (exit {p.returncode}; it needs `unshare -n`: run as root)")
        r = json.loads(p.stdout)
        print(json.dumps(r) if a.json else _table(r))
        return
    print(json.dumps(_inside(a)))


if __name__ == "__main__":
    main()
