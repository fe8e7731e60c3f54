#!/usr/bin/env python3
"""Wait until frames of given CAN ids have been seen on a bus: a readiness signal for scripts
and tests (the simulator's STATUS heartbeats, a controller's SYNCs) instead of a fixed sleep.

    wait_frames.py --interface udp_multicast --ids 0x701,0x702 [--count 1] [--timeout 60]

Every listed id must be seen ``--count`` times. Exit 0 when they are, 1 on timeout or when the
``--while-pid`` process has ended (with what was seen on stderr), 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import os
import sys
import time


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--interface", default="udp_multicast")
    p.add_argument("--channel", default=None)
    p.add_argument("--ids", required=True, help="comma-separated CAN ids (0x… or decimal)")
    p.add_argument("--count", type=int, default=1, help="frames of each id to see (default 1)")
    p.add_argument("--timeout", type=float, default=60.0, help="s (default 60)")
    p.add_argument("--while-pid", type=int, default=None, metavar="PID",
                   help="give up (exit 1) as soon as this process has ended")
    a = p.parse_args(argv)
    try:
        ids = {int(x, 0) for x in a.ids.split(",") if x.strip()}
    except ValueError:
        print(f"--ids: expected CAN ids like 0x701, got {a.ids!r}", file=sys.stderr)
        return 2
    if not ids or a.count < 1 or not a.timeout > 0:
        print("--ids, --count and --timeout must be non-empty and positive", file=sys.stderr)
        return 2
    import can

    from cableloop.config import CanSection
    from cableloop.firmware_iface.bus import bus_kwargs

    # the bus as cableloop opens it (udp_multicast: its IPv4 group, never past this host)
    kw = bus_kwargs(CanSection(), a.interface, a.channel, use_python_can_config=False)
    seen = dict.fromkeys(ids, 0)
    end = time.monotonic() + a.timeout
    kw["receive_own_messages"] = False
    with can.Bus(**kw) as bus:
        while time.monotonic() < end:
            if a.while_pid is not None and not os.path.exists(f"/proc/{a.while_pid}"):
                print(f"wait_frames: process {a.while_pid} ended first", file=sys.stderr)
                return 1
            m = bus.recv(timeout=0.2)
            if m is not None and m.arbitration_id in seen:
                seen[m.arbitration_id] += 1
                if all(n >= a.count for n in seen.values()):
                    return 0
    print(f"wait_frames: timeout after {a.timeout} s, seen {{{', '.join(f'{k:#x}: {n}' for k, n in seen.items())}}}",
          file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
