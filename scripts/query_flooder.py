"""Send zenoh queries at a fixed rate to one key and count the answers (a query flood).

usage: python scripts/query_flooder.py PORT SECONDS RATE KEY
Connects as a zenoh client to tcp/127.0.0.1:PORT; prints one JSON object: queries asked,
answers, the asking rate achieved, and each answer's ``cycles`` field (a status reply).
"""

from __future__ import annotations

import json
import sys
import threading
import time

import zenoh


def main() -> None:
    port, seconds, rate, key = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
    c = zenoh.Config()
    c.insert_json5("mode", '"client"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    cycles: list[object] = []
    lock = threading.Lock()

    def on(reply) -> None:
        if reply.ok is not None:
            with lock:
                cycles.append(json.loads(reply.ok.payload.to_bytes()).get("cycles"))

    asked = 0
    with zenoh.open(c) as s:
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            due = int((time.monotonic() - t0) * rate)
            while asked < due:
                s.get(key, on, timeout=1.0)
                asked += 1
            time.sleep(0.001)
        elapsed = time.monotonic() - t0
        time.sleep(1.0)  # the last answers
    with lock:
        print(json.dumps({"asked": asked, "answered": len(cycles), "rate": asked / elapsed, "cycles": cycles}))


if __name__ == "__main__":
    main()
