"""Host stalls during a real-time test, told apart from a slow controller.

Two pieces of evidence, both needed before a test accepts a safe stop it would otherwise call a
defect (docs/realtime.md, Tests on a busy machine):

- the host stalled threads: a C thread (``stallprobe.c``) beside the processes under test,
  waking every 1 ms on an absolute grid, saw wake-ups late by more than 2·T;
- the loop that stopped was kept from the CPU: its ``run_queue_wait_s`` (the kernel's account of
  the time the thread was runnable but not running, in the ``run``/``sim`` summaries) covers the
  time the stop implies it lost. A controller that is slow by itself (it sleeps or computes too
  long) misses its deadlines without waiting for a CPU.
"""

from __future__ import annotations

import hashlib
import json
import signal
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from cableloop.firmware_iface.cbuild import find_compiler

__all__ = ["Stalls", "StallProbe", "probe_binary", "host_explains"]

SOURCE = Path(__file__).with_name("stallprobe.c")


def probe_binary() -> Path:
    """The compiled probe, built once per source and compiler (in the temp directory)."""
    cc = find_compiler()
    key = hashlib.sha256(cc.encode() + SOURCE.read_bytes()).hexdigest()[:16]
    out = Path(tempfile.gettempdir()) / f"cableloop-stallprobe-{key}"
    if not out.is_file():
        tmp = out.with_suffix(".tmp")
        subprocess.run([cc, "-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", str(SOURCE), "-o", str(tmp)],
                       check=True, capture_output=True, timeout=120)
        tmp.replace(out)
    return out


@dataclass(frozen=True)
class Stalls:
    """What the probe saw: ``over_us[x]`` wake-ups later than x µs of ``wakeups``."""

    period_us: int
    seconds: float
    wakeups: int
    max_us: float
    over_us: dict[int, int]

    def over(self, us: int) -> int:
        return self.over_us[us]

    def summary(self) -> str:
        return (f"host stalls over {self.seconds:.1f} s: max {self.max_us:.0f} µs, "
                + ", ".join(f">{k} µs: {v}" for k, v in self.over_us.items() if v))


def host_explains(stalls: Stalls, run_queue_wait_s: float | None, lost_s: float) -> bool:
    """Whether host overload explains a loop losing ``lost_s`` seconds (e.g. deadline misses × 2·T,
    the least each miss loses): the probe saw stalls over 2 ms and the loop waited for a CPU at
    least that long."""
    return stalls.over(2000) >= 1 and run_queue_wait_s is not None and run_queue_wait_s >= lost_s


class StallProbe:
    """``with StallProbe() as p: …`` then ``p.stalls``: the host's stalls during the block."""

    def __init__(self, period_us: int = 1000) -> None:
        self.period_us = period_us
        self.stalls: Stalls | None = None
        self._p: subprocess.Popen[str] | None = None

    def __enter__(self) -> StallProbe:
        self._p = subprocess.Popen([str(probe_binary()), str(self.period_us)], stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, text=True)
        assert self._p.stderr is not None
        line = self._p.stderr.readline()  # its first measured wake-up
        assert line.strip() == "ready", line
        return self

    def __exit__(self, *exc: object) -> None:
        assert self._p is not None
        self._p.send_signal(signal.SIGTERM)
        out, _ = self._p.communicate(timeout=30)
        d = json.loads(out)
        self.stalls = Stalls(d["period_us"], d["seconds"], d["wakeups"], d["max_us"],
                             {int(k): v for k, v in d["over_us"].items()})
