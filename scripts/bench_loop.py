"""Real-time benchmark: the controller's loop against this machine's timing floor, same run.

Loops at ``[control] rate``, interleaved in ``--rounds`` rounds (default 3) so that the
VM's drifting noise falls on all alike, ``--seconds`` per loop in all (default 60):
1. the controller (``cableloop run``) with its ``[control] timing`` strategy (or
   ``--strategy``) against ``cableloop sim`` in another process over udp_multicast, inside
   a private network namespace (needs ``unshare -n``);
2. C baseline ``clock_nanosleep(TIMER_ABSTIME)`` loop, doing nothing;
3. C baseline spin loop, doing nothing;
2 and 3 twice (``--neighbour both``, the default): with the other CPUs idle, and with a
periodic load on them (``scripts/c/neighbour_load.c``) using the CPU share the simulator
process used during that round's controller run: the controller never runs with an idle
neighbour, and on this VM a busy neighbour vCPU worsens a loop's floor (measured: the C spin
loop's per-round p99 0.1-0.4 µs instead of 0.02, five times the > 2·T stalls). The goal
ratio is given against both floors.
With ``[control] cpu_dma_latency`` set, that wake-up latency request is held for the whole
benchmark (the C loops run in the same machine state as the controller).
Placement: with ``[control] cpu`` set (e.g. ``--control cpu=1``) the C loops run on that
CPU too and the simulator process on the others (the nodes are separate hardware on a real
rig: the plant must not share the controller's core); without it nothing is pinned.
Reports, pooled over the rounds and per round: period error |period - T| p50/p99/p99.9/max
and missed deadlines (period > ``deadline_factor``·T) for all three; the controller's
per-cycle compute (estimate + Eq. 11 + guard) and SYNC send times; the ratio of its
period-error p99 to the better baseline's (goal <= 1.25), and in how many rounds it holds,
with how well the rounds resolve it (``bench_stats``: the ratio's spread over resamplings of
the rounds, the share of periods over 1.25 µs per loop, a sign test of the noisy rounds);
the host's steal time on the loops' CPU during each loop's run (/proc/stat: the share of a
noisy round that the hypervisor took); the CPU cost of receiving a
frame on each python-can path (stock VirtualBus, LeanVirtualBus, udp_multicast).

Usage: .venv/bin/python scripts/bench_loop.py [CONFIG] [--seconds S] [--rounds R]
       [--strategy sleep|sleep_spin|spin] [--control KEY=VALUE ...]
       [--neighbour idle|loaded|both] [--keep DIR] [--plot PNG] [--json]
       .venv/bin/python scripts/bench_loop.py --report DIR [--plot PNG] [--json]
Timing numbers are never asserted in tests: this machine is a shared VM.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_stats import GOAL_RATIO, RATIO_FLOOR_US, bootstrap_ratio, noisy_rounds, ratio, share_over

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).with_name("cableloop")
# the C loops of each floor: with the simulator's CPUs idle, and loaded as the simulator loads them
FLOORS = {"idle": ("c_sleep", "c_spin"), "loaded": ("c_sleep_loaded", "c_spin_loaded")}
LABELS = {"c_sleep": "C clock_nanosleep", "c_spin": "C spin", "c_sleep_loaded": "C clock_nanosleep, neighbour load",
          "c_spin_loaded": "C spin, neighbour load", "controller": "controller"}


def period_stats(periods: np.ndarray, T: float, factor: float) -> dict:
    """Period error |period - T| percentiles (µs) and deadline misses (period > factor·T)."""
    p = np.asarray(periods, dtype=float)
    err = np.abs(p - T) * 1e6
    if err.size == 0:
        nan = float("nan")
        return {"cycles": 0, "period_error_p50_us": nan, "period_error_p99_us": nan,
                "period_error_p99_9_us": nan, "period_error_max_us": nan, "deadline_misses": 0}
    q = np.percentile(err, [50, 99, 99.9])
    return {"cycles": int(p.size), "period_error_p50_us": float(q[0]), "period_error_p99_us": float(q[1]),
            "period_error_p99_9_us": float(q[2]), "period_error_max_us": float(err.max()),
            "deadline_misses": int(np.sum(p > factor * T))}


def steal_s(cpus: set[int] | None = None, stat: Path = Path("/proc/stat")) -> float:
    """Time (s) the hypervisor ran something else while these virtual CPUs wanted to run
    (``steal`` in /proc/stat; all CPUs for None); NaN where the kernel does not account it."""
    try:
        lines = stat.read_text().splitlines()
    except OSError:
        return math.nan
    total, seen = 0, False
    for line in lines:
        f = line.split()
        if not f or not f[0].startswith("cpu") or f[0] == "cpu" or len(f) < 9:
            continue
        if cpus is None or int(f[0][3:]) in cpus:
            total, seen = total + int(f[8]), True
    return total / os.sysconf("SC_CLK_TCK") if seen else math.nan


def _pin(cpus: set[int] | None):
    return None if not cpus else (lambda: os.sched_setaffinity(0, cpus))


def _exe(name: str, build: Path) -> Path:
    """scripts/c/NAME.c compiled into ``build`` (once)."""
    exe = build / name
    if not exe.exists():
        cc = shutil.which("cc") or shutil.which("gcc")
        if cc is None:
            raise SystemExit("bench_loop: needs a C compiler (apt-get install gcc)")
        subprocess.run([cc, "-O2", "-Wall", "-Wextra", "-Werror", "-std=c11", "-o", str(exe),
                        str(ROOT / f"scripts/c/{name}.c"), "-lm"], check=True)
    return exe


def _baseline(mode: str, rate: float, seconds: float, factor: float, build: Path, raw: Path,
              cpus: set[int] | None, phase: float, neighbour: tuple[set[int] | None, float] | None = None
              ) -> tuple[np.ndarray, float | None]:
    """Run one C loop, with ``neighbour = (cpus, duty)`` a periodic load beside it; its
    periods (s) and the CPU share the load used (None without one)."""
    load = None
    if neighbour is not None:
        load = subprocess.Popen([str(_exe("neighbour_load", build)), str(rate), str(seconds + 1.0),
                                 f"{neighbour[1]:.4f}", str(phase)], stdout=subprocess.PIPE, text=True,
                                preexec_fn=_pin(neighbour[0]))
    try:
        subprocess.run([str(_exe("timing_baseline", build)), mode, str(rate), str(seconds), str(factor), str(raw),
                        str(phase)], check=True, capture_output=True, text=True, preexec_fn=_pin(cpus))
    finally:
        share = None
        if load is not None:
            out, _ = load.communicate(timeout=seconds + 30)
            share = float(json.loads(out)["cpu_share"]) if load.returncode == 0 else None
    return np.loadtxt(raw, ndmin=1), share


def _cpu_s(pid: int) -> float:
    """CPU time (s, user + system) of process ``pid`` so far (/proc/PID/stat)."""
    f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def _recv_cost(n: int = 20000) -> dict:
    """CPU µs per received frame (send + recv in this process, CPU time of the receive only)."""
    import can

    from cableloop.firmware_iface.frames import make_feedback
    from cableloop.firmware_iface.leanbus import LeanVirtualBus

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


def _write_config(config: Path, overrides: dict[str, str], work: Path) -> Path:
    import re

    text = config.read_text()
    for key, value in overrides.items():  # [control] keys, TOML values
        text = re.sub(rf"(?m)^{re.escape(key)}\s*=.*$", "", text).replace("[control]", f"[control]\n{key} = {value}", 1)
    cfg = work / "bench.toml"
    cfg.write_text(text)
    return cfg


def _controller(cfg_path: Path, c, seconds: float, work: Path, tag: str, sim_cpus: set[int] | None) -> dict:
    """One controller run against a simulator process; its summary and per-cycle timing log."""
    from cableloop.mechanism.frequency import default_amplitude, direction_vector, feasible_frequency
    from cableloop.mechanism.geometry import Mechanism

    mech = Mechanism.from_sections(c.mechanism, c.spring)
    amp = 0.5 * default_amplitude(mech, "centre")
    w = 0.5 * feasible_frequency(mech, direction_vector(mech, "centre"), amp, c.control.tension_margin).omega_max
    periods = max(1, math.ceil(seconds * w / (2 * math.pi)) - 2)
    log = work / f"timing-{tag}.csv"
    sim = subprocess.Popen([str(BIN), "sim", str(cfg_path), "--interface", "udp_multicast", "--mode", "realtime",
                            "--json"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                           preexec_fn=_pin(sim_cpus))
    try:
        time.sleep(2.0)
        cpu0 = _cpu_s(sim.pid)
        run = subprocess.run([str(BIN), "run", str(cfg_path), "--can", "udp_multicast", "--periods", str(periods),
                              "--ramp-periods", "1", "--json", "--timing-log", str(log)], capture_output=True,
                             text=True, timeout=seconds * 3 + 60)
        sim_cpu = _cpu_s(sim.pid) - cpu0
    finally:
        sim.terminate()
        sim_out, _ = sim.communicate(timeout=30)
    try:
        ss = json.loads(sim_out)
        sim_summary = {k: ss.get(k) for k in ("cmds", "slack_events", "node_states", "node_faults")}
    except ValueError:
        sim_summary = {"error": "no summary from cableloop sim"}
    if not run.stdout.strip():
        raise SystemExit(f"bench_loop: cableloop run failed: {run.stderr}")
    s = json.loads(run.stdout)
    if "cycles" not in s:  # refused or stopped before the plan: its own error, not a traceback here
        raise SystemExit(f"bench_loop: cableloop run did not run the plan (exit {run.returncode}): "
                         f"{run.stdout.strip()[:600]} {run.stderr.strip()[-600:]}")
    # the simulator's CPU share over the controller's loop (it idles while `run` starts up)
    sim_summary["cpu_share"] = min(0.95, sim_cpu / max(s["cycles"] / c.control.rate, 1e-3))
    col = _timing_log(log)
    return {"summary": s, "sim": sim_summary, "periods": col["period_s"], "starts": col["t_s"],
            "computes": col["compute_s"], "sends": col["sync_send_s"],
            "planned_cycles": int(round(s["preflight"]["duration"] * c.control.rate))}


def _timing_log(path: Path) -> dict[str, np.ndarray]:
    """The columns of a ``cableloop run --timing-log`` CSV (empty cells, e.g. the first period, left out)."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    keys = rows[0].keys() if rows else ()
    return {k: np.array([float(r[k]) for r in rows if r[k]]) for k in keys}


def _us(x: np.ndarray) -> dict:
    if len(x) == 0:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan")}
    q = np.percentile(np.asarray(x) * 1e6, [50, 99])
    return {"p50": float(q[0]), "p99": float(q[1]), "max": float(np.max(x) * 1e6)}


def _inside(a: argparse.Namespace) -> dict:
    """In the private namespace: the benchmark, its raw files in ``--keep`` or a temporary
    directory removed afterwards."""
    subprocess.run(["ip", "link", "set", "lo", "up"], check=True)
    subprocess.run(["ip", "route", "add", "224.0.0.0/4", "dev", "lo"], check=True)
    os.environ["CABLELOOP_NETNS"] = "1"
    if a.keep:
        work = Path(a.keep)
        work.mkdir(parents=True, exist_ok=True)
        res = _bench(a, work)
        (work / "bench.json").write_text(json.dumps(res))
        return res
    with tempfile.TemporaryDirectory(prefix="cableloop-bench-") as d:
        return _bench(a, Path(d))


def _bench(a: argparse.Namespace, work: Path) -> dict:
    from cableloop.config import load_config

    cfg_path = _write_config(Path(a.config), _overrides(a), work)
    c = load_config(cfg_path)
    T, factor = 1.0 / c.control.rate, c.control.deadline_factor
    ctrl_cpu = c.control.cpu
    all_cpus = set(os.sched_getaffinity(0))
    loop_cpus = {ctrl_cpu} if ctrl_cpu is not None else None
    sim_cpus = (all_cpus - {ctrl_cpu}) or None if ctrl_cpu is not None else None
    chunk = a.seconds / a.rounds
    # [control] cpu_dma_latency holds for the whole benchmark, C loops included: the same
    # machine state for all three (the controller takes its own hold as well)
    from cableloop.controller.timing import hold_cpu_latency

    latency = hold_cpu_latency(c.control.cpu_dma_latency)
    res: dict = {"rate_hz": c.control.rate, "seconds": a.seconds, "rounds": a.rounds, "deadline_factor": factor,
                 "timing": c.control.timing, "realtime": c.control.realtime, "grid_phase": c.control.grid_phase,
                 "cpu_dma_latency": c.control.cpu_dma_latency, "cpu_latency_hold": latency.message,
                 "placement": {"controller_and_c_loops": sorted(loop_cpus) if loop_cpus else "any",
                               "simulator": sorted(sim_cpus) if sim_cpus else "any"}, "per_round": []}
    floors = [f for f in ("idle", "loaded") if a.neighbour in (f, "both")]
    if loop_cpus is None and "loaded" in floors:
        # unpinned, the load could share the C loop's CPU: that would be a load on the loop, not beside it
        floors = ["idle"]
        res["neighbour_note"] = "neighbour load skipped: it needs [control] cpu (e.g. --control cpu=1)"
        print(f"bench_loop: {res['neighbour_note']}", file=sys.stderr)
    c_loops = [k for f in floors for k in FLOORS[f]]
    loops = ["controller"] + c_loops
    pooled: dict[str, list] = {k: [] for k in loops + ["computes", "sends"]}
    steal_sum = {k: [0.0, 0.0] for k in loops}
    shares: list[float] = []
    for r in range(a.rounds):
        print(f"bench_loop: round {r + 1}/{a.rounds}: controller, then " + ", ".join(c_loops)
              + f", {chunk:g} s each ...", file=sys.stderr)
        ph = c.control.grid_phase  # the C loops on the controller's grid (same distance from the tick)
        # the host's steal on the loop's CPU(s) per s of each loop's run (the controller's: its
        # process from start to exit): says whether a noisy round was the hypervisor's
        steal: dict[str, tuple[float, float]] = {}
        periods: dict[str, np.ndarray] = {}
        t0, s0 = time.monotonic(), steal_s(loop_cpus)
        run = _controller(cfg_path, c, chunk, work, str(r), sim_cpus)
        steal["controller"] = (steal_s(loop_cpus) - s0, time.monotonic() - t0)
        periods["controller"] = run["periods"]
        share = run["sim"].get("cpu_share") or 0.0
        shares.append(share)
        load_share = None
        for k in c_loops:
            mode = "sleep" if k.startswith("c_sleep") else "spin"
            nb = (sim_cpus, share) if k.endswith("_loaded") else None
            t0, s0 = time.monotonic(), steal_s(loop_cpus)
            periods[k], got = _baseline(mode, c.control.rate, chunk, factor, work, work / f"{k}-{r}.txt", loop_cpus,
                                        ph, nb)
            steal[k] = (steal_s(loop_cpus) - s0, time.monotonic() - t0)
            load_share = got if got is not None else load_share
        for k, (st, wall) in steal.items():
            steal_sum[k][0] += st
            steal_sum[k][1] += wall
        s = run["summary"]
        rnd = {k: period_stats(periods[k], T, factor) for k in loops}
        rnd.update({"compute_us": _us(run["computes"]), "sync_send_us": _us(run["sends"]),
                    "completed": s["completed"], "estop": s["estop"], "guard": s["guard"], "cycles": s["cycles"],
                    "planned_cycles": run["planned_cycles"], "late_feedback_cycles": s["late_feedback_cycles"],
                    "tracking_rms_um": 1e6 * s["tracking_rms"]["estimate"], "sync_timing": s.get("sync_timing"),
                    "realtime_measures": s.get("realtime_measures"), "sim": run["sim"],
                    "neighbour_load_share": load_share,
                    "steal_ms_per_s": {k: 1e3 * st / wall for k, (st, wall) in steal.items()}})
        for f in floors:
            sl, sp = FLOORS[f]
            rnd[f"p99_ratio_{f}"] = ratio(rnd["controller"]["period_error_p99_us"], rnd[sl]["period_error_p99_us"],
                                          rnd[sp]["period_error_p99_us"])
        res["per_round"].append(rnd)
        for k in loops:
            pooled[k].append(periods[k])
        pooled["computes"].append(run["computes"])
        pooled["sends"].append(run["sends"])
    cat = {k: np.concatenate(v) for k, v in pooled.items()}
    for k in loops:
        res[k] = period_stats(cat[k], T, factor)
    res["compute_us"], res["sync_send_us"] = _us(cat["computes"]), _us(cat["sends"])
    res["simulator_cpu_share"] = shares
    res["floors"] = floors
    errors = {k: [np.abs(p - T) * 1e6 for p in pooled[k]] for k in loops}  # per round, µs
    _goals(res, errors, loops)
    if a.plot:
        res["plot"] = str(_plot(errors, loops, res, Path(a.plot)))
    res["steal_ms_per_s"] = {k: 1e3 * st / wall for k, (st, wall) in steal_sum.items()}
    latency.release()
    print("bench_loop: receive path ...", file=sys.stderr)
    res["recv"] = _recv_cost()
    return res


def _goals(res: dict, errors: dict[str, list[np.ndarray]], loops: list[str]) -> None:
    """The goal against each floor of ``res["floors"]``, and how well the rounds resolve it."""
    res["share_over_goal_us"] = {k: share_over(errors[k]) for k in loops}
    for f in res["floors"]:
        sl, sp = FLOORS[f]
        per = lambda k: [x[k]["period_error_p99_us"] for x in res["per_round"]]  # noqa: E731
        res[f"goal_{f}"] = {
            "best_baseline_p99_us": min(res[sl]["period_error_p99_us"], res[sp]["period_error_p99_us"]),
            "p99_ratio_pooled": ratio(res["controller"]["period_error_p99_us"], res[sl]["period_error_p99_us"],
                                      res[sp]["period_error_p99_us"]),
            "p99_ratio_spread": bootstrap_ratio(errors["controller"], [errors[sl], errors[sp]]).as_dict(),
            "p99_ratio_median_of_rounds": float(np.median([x[f"p99_ratio_{f}"] for x in res["per_round"]])),
            "rounds_meeting_goal": sum(x[f"p99_ratio_{f}"] <= GOAL_RATIO for x in res["per_round"]),
            "noisy_rounds": noisy_rounds(per("controller"), [per(sl), per(sp)]).as_dict()}


def _kept_errors(work: Path, res: dict) -> tuple[dict[str, list[np.ndarray]], list[str]]:
    """Per-round period errors (µs) of a ``--keep`` directory's raw files."""
    T = 1.0 / res["rate_hz"]
    loops = ["controller"] + [k for f in res["floors"] for k in FLOORS[f]]
    errors: dict[str, list[np.ndarray]] = {k: [] for k in loops}
    for r in range(res["rounds"]):
        errors["controller"].append(np.abs(_timing_log(work / f"timing-{r}.csv")["period_s"] - T) * 1e6)
        for k in loops[1:]:
            errors[k].append(np.abs(np.loadtxt(work / f"{k}-{r}.txt", ndmin=1) - T) * 1e6)
    return errors, loops


def _report(work: Path, plot: str | None) -> dict:
    """A kept benchmark re-reported from its raw files (the goal statistics and plot recomputed)."""
    try:
        res = json.loads((work / "bench.json").read_text())
        errors, loops = _kept_errors(work, res)
        _goals(res, errors, loops)
    except (OSError, ValueError, KeyError) as e:
        raise SystemExit(f"bench_loop: --report {work}: expected the directory of a finished --keep run "
                         f"(bench.json, timing-R.csv, LOOP-R.txt): {type(e).__name__}: {e}") from None
    if plot:
        res["plot"] = str(_plot(errors, loops, res, Path(plot)))
    return res


def _plot(errors: dict[str, list[np.ndarray]], loops: list[str], res: dict, out: Path) -> Path:
    """PNG: the share of periods off by more than x (pooled, log-log) and each round's p99, per loop."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(13, 5))
    for k in loops:
        e = np.sort(np.concatenate(errors[k]))
        share = 1.0 - np.arange(e.size) / e.size
        keep = e > 0.01
        a.loglog(e[keep], share[keep], lw=1.6 if k == "controller" else 1.0, label=LABELS[k])
        per = [max(x[k]["period_error_p99_us"], 1e-2) for x in res["per_round"]]
        b.semilogy(np.arange(1, len(per) + 1), per, "o-", ms=3, lw=1.6 if k == "controller" else 1.0,
                   label=LABELS[k])
    a.axvline(GOAL_RATIO * RATIO_FLOOR_US, color="k", ls=":", lw=1)
    a.axhline(0.01, color="k", ls="--", lw=0.8)
    a.set(xlabel="period error |period - T| (µs)", ylabel="share of periods with a larger error",
          title=f"pooled over {res['rounds']} rounds (dashed: 1 %, the p99; dotted: {GOAL_RATIO:g} µs)")
    a.legend(fontsize=8)
    b.axhline(GOAL_RATIO * RATIO_FLOOR_US, color="k", ls=":", lw=1)
    b.set(xlabel="round", ylabel="period-error p99 (µs)", title="per round (interleaved, same minutes)")
    b.legend(fontsize=8)
    fig.suptitle(f"{res.get('rate_hz', 1000):g} Hz; controller: {res.get('timing', '?')}"
                 f"{', SCHED_FIFO' if res.get('realtime') else ''}; {res.get('cpu_latency_hold', '')}", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _table(r: dict) -> str:
    name = f"controller ({r['timing']}{', SCHED_FIFO' if r['realtime'] else ''})"
    labels = dict(LABELS, controller=name)
    keys = [k for f in r["floors"] for k in FLOORS[f]] + ["controller"]
    pl = r["placement"]
    sh = r["simulator_cpu_share"]
    out = [f"{r['rate_hz']:g} Hz, {r['seconds']:g} s per loop in {r['rounds']} interleaved rounds; placement: "
           f"controller and C loops on CPU {pl['controller_and_c_loops']}, simulator (and the neighbour load) on "
           f"{pl['simulator']}; all loops on the grid (k + {r['grid_phase']:g})·T of CLOCK_MONOTONIC; "
           f"{r['cpu_latency_hold']}",
           f"simulator CPU share during the controller runs (the neighbour load's duty): median "
           f"{float(np.median(sh)):.2f}, {min(sh):.2f}-{max(sh):.2f}",
           f"period error |period - T| in µs, pooled; miss = period > {r['deadline_factor']:g}·T"
           + (f" ({r['neighbour_note']})" if r.get("neighbour_note") else ""),
           f"{'loop':38s} {'p50':>8s} {'p99':>8s} {'p99.9':>8s} {'max':>9s} {'misses':>7s}   p99 per round"]
    for k in keys:
        x = r[k]
        per = " ".join(f"{rnd[k]['period_error_p99_us']:.1f}" for rnd in r["per_round"])
        out.append(f"{labels[k]:38s} {x['period_error_p50_us']:8.1f} {x['period_error_p99_us']:8.1f} "
                   f"{x['period_error_p99_9_us']:8.1f} {x['period_error_max_us']:9.1f} {x['deadline_misses']:7d}   {per}")  # noqa: E501
    for f in r["floors"]:
        g = r[f"goal_{f}"]
        out.append(f"controller p99 / max(better C p99 with the neighbour {f}, {RATIO_FLOOR_US:g} µs) = "
                   f"{g['p99_ratio_pooled']:.2f} pooled, {g['p99_ratio_median_of_rounds']:.2f} median of rounds "
                   f"({', '.join(format(x[f'p99_ratio_{f}'], '.2f') for x in r['per_round'])}) (goal <= {GOAL_RATIO:g}: "  # noqa: E501
                   f"met in {g['rounds_meeting_goal']} of {r['rounds']} rounds)")
        sp, nr = g["p99_ratio_spread"], g["noisy_rounds"]
        out.append(f"  resampling the rounds ({sp['resamples']}×): pooled ratio {sp['p2_5']:.2f}-{sp['p97_5']:.2f} "
                   f"(95 %), median {sp['p50']:.2f}; rounds with p99 > {GOAL_RATIO * RATIO_FLOOR_US:g} µs: controller "
                   f"only {nr['controller_only']}, better C loop only {nr['floor_only']}, both {nr['both']} "
                   f"(sign test p = {nr['sign_test_p']:.2f})")
    out.append(f"periods off by more than {GOAL_RATIO * RATIO_FLOOR_US:g} µs: "
               + ", ".join(f"{labels[k]} {100 * r['share_over_goal_us'][k]:.2f} %" for k in keys))
    st = r["steal_ms_per_s"]
    out.append("host steal on the loop's CPU (ms per s of the loop's run; /proc/stat): "
               + ", ".join(f"{labels[k]} {st[k]:.2f}" for k in keys))
    tr = [x["tracking_rms_um"] for x in r["per_round"]]
    out.append(f"controller tracking (estimate vs plan) RMS per round: median {float(np.median(tr)):.1f} µm, "
               f"max {max(tr):.1f} µm")
    for i, rnd in enumerate(r["per_round"]):
        if not rnd["completed"]:
            out.append(f"round {i + 1}: controller run ended early: {rnd['cycles']} of {rnd['planned_cycles']} cycles "
                       f"(guard {rnd['guard']}, e-stop {rnd['estop']})")
        if rnd["sim"].get("slack_events") or set((rnd["sim"].get("node_faults") or {}).values()) - {"NONE"}:
            out.append(f"round {i + 1}: simulator: slack events {rnd['sim'].get('slack_events')}, "
                       f"node faults {rnd['sim'].get('node_faults')}")
    cu, su = r["compute_us"], r["sync_send_us"]
    out.append(f"controller compute (estimate + Eq. 11 + guard): p50 {cu['p50']:.0f} µs, p99 {cu['p99']:.0f} µs "
               f"(goal <= 150), max {cu['max']:.0f} µs; per round p99 "
               + ", ".join(f"{x['compute_us']['p99']:.0f}" for x in r["per_round"]))
    out.append(f"SYNC send (cycle start → CMD handed to python-can's udp_multicast): p50 {su['p50']:.0f} µs, "
               f"p99 {su['p99']:.0f} µs, max {su['max']:.0f} µs")
    rt = r["per_round"][0]["realtime_measures"]
    if rt:
        out.append("real-time measures: " + "; ".join(rt))
    out.append("CPU per frame (send / receive): " + ", ".join(
        f"{k} {v['send_cpu_us_per_frame']:.1f} / {v['recv_cpu_us_per_frame']:.1f} µs" for k, v in r["recv"].items()))
    return "\n".join(out)


def _overrides(a: argparse.Namespace) -> dict[str, str]:
    strategy = getattr(a, "strategy", None)
    out = {"timing": f'"{strategy}"'} if strategy else {}
    for item in a.control:
        key, sep, value = item.partition("=")
        if not sep or not key.strip().isidentifier():
            raise SystemExit(f"bench_loop: --control {item!r}: expected KEY=VALUE (a [control] key, a TOML value)")
        out[key.strip()] = value.strip()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", nargs="?", default=str(ROOT / "configs/planar.toml"))
    ap.add_argument("--seconds", type=float, default=60.0, help="per loop, all rounds together (default 60)")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds (default 3)")
    ap.add_argument("--strategy", choices=("sleep", "sleep_spin", "spin"), default=None,
                    help="override [control] timing for the controller run")
    ap.add_argument("--control", action="append", default=[], metavar="KEY=VALUE",
                    help="override a [control] key for the controller run (TOML value), e.g. "
                         "--control realtime=true --control spin_window=0.0003; repeatable")
    ap.add_argument("--neighbour", choices=("idle", "loaded", "both"), default="both",
                    help="the C baselines with the simulator's CPUs idle, loaded with the simulator's measured "
                         "CPU share (scripts/c/neighbour_load.c), or both (default)")
    ap.add_argument("--keep", metavar="DIR", help="keep the raw data (per-cycle timing logs, the C loops' "
                    "periods, bench.json) in DIR; by default a temporary directory, removed at the end")
    ap.add_argument("--plot", metavar="PNG", help="write a plot: share of periods over each error (pooled) "
                    "and each round's p99, per loop")
    ap.add_argument("--report", metavar="DIR", help="run nothing: report (and --plot) a finished --keep DIR "
                    "again from its raw files")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ap.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.report:
        given = [("CONFIG" if d == "config" else f"--{d}") for d in ("config", "seconds", "rounds", "strategy",
                                                                        "control", "neighbour", "keep")
                 if getattr(a, d) != ap.get_default(d)]
        if given:
            raise SystemExit(f"bench_loop: --report DIR runs nothing: it takes only --plot and --json, got "
                             f"{', '.join(given)}")
        r = _report(Path(a.report), a.plot)
        print(json.dumps(r) if a.json else _table(r))
        return
    if not a.inside:
        if a.rounds < 1 or not a.seconds / a.rounds >= 2.0:
            raise SystemExit(f"bench_loop: --seconds {a.seconds:g} / --rounds {a.rounds}: expected >= 1 round "
                             "of >= 2 s each")
        cmd = ["unshare", "-n", sys.executable, __file__, "--inside", a.config, "--seconds", str(a.seconds),
               "--rounds", str(a.rounds)]
        cmd += ["--strategy", a.strategy] if a.strategy else []
        cmd += ["--neighbour", a.neighbour]
        cmd += ["--keep", str(Path(a.keep).resolve())] if a.keep else []
        cmd += ["--plot", str(Path(a.plot).resolve())] if a.plot else []
        for item in a.control:
            cmd += ["--control", item]
        _overrides(a)  # refuse a malformed override before anything runs
        p = subprocess.run(cmd, stdout=subprocess.PIPE, text=True)  # progress (stderr) as it happens
        if p.returncode != 0:
            raise SystemExit(f"bench_loop: the benchmark failed (exit {p.returncode}; its messages above; it needs "
                             "`unshare -n`: run as root)")
        r = json.loads(p.stdout)
        print(json.dumps(r) if a.json else _table(r))
        return
    print(json.dumps(_inside(a)))


if __name__ == "__main__":
    main()
