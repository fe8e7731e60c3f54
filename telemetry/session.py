"""zenoh sessions from ``[telemetry]`` (+ the command-line overrides), always explicit.

Multicast scouting is off unless ``multicast_scouting = true``: peers find each
other through the listed endpoints (and a router, if any), so nothing is sent
to a multicast group by default.
"""

from __future__ import annotations

import json

from cableloop.config import TelemetrySection
from cableloop.errors import ConfigError

__all__ = ["zenoh_config", "open_session"]


def zenoh_config(sec: TelemetrySection, mode: str | None = None):
    import zenoh

    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode or sec.mode))
    c.insert_json5("scouting/multicast/enabled", json.dumps(bool(sec.multicast_scouting)))
    c.insert_json5("listen/endpoints", json.dumps(list(sec.listen)))
    c.insert_json5("connect/endpoints", json.dumps(list(sec.connect)))
    return c


def open_session(sec: TelemetrySection, mode: str | None = None):
    """An open zenoh session (use as a context manager); ConfigError (exit 2) if zenoh refuses."""
    try:
        import zenoh
    except ImportError:
        raise ConfigError("telemetry: eclipse-zenoh is not installed (pip install 'cableloop[telemetry]')") from None
    try:
        return zenoh.open(zenoh_config(sec, mode))
    except Exception as e:  # zenoh.ZError: bad endpoint, port in use, no router reachable in client mode
        raise ConfigError(f"telemetry: cannot open a zenoh session (mode {mode or sec.mode}, listen "
                          f"{list(sec.listen)}, connect {list(sec.connect)}): {e}") from None
