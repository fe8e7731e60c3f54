"""Per-cycle cost of telemetry on the control loop (what the loop thread pays).

Runs the same lockstep HIL twice (planar, paper's sinusoid), without and with
telemetry to a zenoh peer on 127.0.0.1 that a subscriber drains, and reports
the loop side's cost per cycle (the decimated tap: an append to a deque) and
the controller's compute percentiles in both runs. Usage:
.venv/bin/python scripts/bench_telemetry.py [--periods N] [--json]
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from cableloop.app.hil import run_hil
from cableloop.config import TelemetrySection, load_config
from cableloop.controller.trajectory import Sinusoid
from cableloop.mechanism.frequency import direction_vector
from cableloop.mechanism.geometry import Mechanism

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=20)
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    a = ap.parse_args()
    cfg = load_config(ROOT / "configs/planar.toml")
    mech = Mechanism.from_sections(cfg.mechanism, cfg.spring)
    traj = Sinusoid(direction_vector(mech, "centre"), 0.15, 10.0, periods=a.periods, ramp_periods=1)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    off = run_hil(cfg, traj).summary
    taps: list[float] = []
    received = [0]

    def timed(ctrl):
        notify = ctrl._notify  # the controller's call of its observers, timed where it runs

        def wrapper():
            t0 = time.perf_counter()
            notify()
            taps.append(time.perf_counter() - t0)

        ctrl._notify = wrapper

    # The viewer is another process (as in use): its callbacks must not share this GIL.
    viewer = subprocess.Popen([str(Path(sys.executable).with_name("cableloop")), "echo", "cableloop/**",
                               "--zenoh-listen", f"tcp/127.0.0.1:{port}", "--json"],
                              stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    time.sleep(1.5)
    sec = TelemetrySection(enabled=True, connect=(f"tcp/127.0.0.1:{port}",))
    first = {}

    def on_cycle(ctrl, truth):
        if "wrapped" not in first:
            first["wrapped"] = True
            timed(ctrl)

    on = run_hil(cfg, traj, telemetry=sec, on_cycle=on_cycle).summary
    time.sleep(1.0)
    viewer.terminate()
    received[0] = sum(1 for line in viewer.communicate(timeout=20)[0].splitlines() if line.strip())
    t = np.asarray(taps) * 1e6
    out = {"cycles": on["cycles"], "tap_us_p50": float(np.percentile(t, 50)), "tap_us_p99": float(np.percentile(t, 99)),
           "tap_us_max": float(t.max()), "tap_us_mean": float(t.mean()),
           "compute_p50_us_off": off["timing"]["compute_p50_us"], "compute_p99_us_off": off["compute_p99_us"],
           "compute_p50_us_on": on["timing"]["compute_p50_us"], "compute_p99_us_on": on["compute_p99_us"],
           "published": on["telemetry"]["published"], "dropped": on["telemetry"]["dropped"],
           "received": received[0]}
    print(json.dumps(out) if a.json else
          f"telemetry tap (loop side) per cycle: mean {out['tap_us_mean']:.2f} µs, p50 {out['tap_us_p50']:.2f}, "
          f"p99 {out['tap_us_p99']:.2f}, max {out['tap_us_max']:.1f} µs over {len(t)} cycles\n"
          f"controller compute p50/p99 without telemetry {out['compute_p50_us_off']:.0f}/{out['compute_p99_us_off']:.0f}"  # noqa: E501
          f" µs, with {out['compute_p50_us_on']:.0f}/{out['compute_p99_us_on']:.0f} µs (lockstep: the simulator and the"
          f" telemetry worker share this process)\npublished {out['published']}, dropped {out['dropped']}, "
          f"received by the viewer {out['received']}")


if __name__ == "__main__":
    main()
