"""zenoh sessions from ``[telemetry]`` (+ the command-line overrides), always explicit.

Multicast scouting is off unless ``multicast_scouting = true``: peers find each
other through the listed endpoints (and a router, if any), so nothing is sent
to a multicast group by default, and nothing listens unless an endpoint is
given. ``zenoh_config`` (a zenoh JSON5 file) is the base for what ``[telemetry]``
does not say: TLS certificates, user/password, access control; ``mode`` and
scouting come from ``[telemetry]`` (or the command line), its endpoints replace
the file's where given.
"""

from __future__ import annotations

import json

from cableloop.config import TelemetrySection
from cableloop.errors import ConfigError

__all__ = ["zenoh_config", "open_session", "SECURE_SCHEMES"]

SECURE_SCHEMES = ("tls", "quic")
"""endpoint schemes that need certificates (from a ``zenoh_config`` file)"""


def zenoh_config(sec: TelemetrySection, mode: str | None = None):
    """The zenoh config of ``sec``; ConfigError naming the file if zenoh refuses it."""
    import zenoh

    if sec.zenoh_config:
        try:
            c = zenoh.Config.from_file(sec.zenoh_config)
        except Exception as e:  # zenoh.ZError: missing file, bad JSON5, unknown key
            raise ConfigError(f"telemetry.zenoh_config: {sec.zenoh_config}: {e}") from None
    else:
        c = zenoh.Config()
        for ep in (*sec.listen, *sec.connect):
            if ep.partition("/")[0] in SECURE_SCHEMES:
                raise ConfigError(f"telemetry: endpoint {ep!r} needs certificates: give a zenoh config file with "
                                  "transport/link/tls (--zenoh-config FILE or [telemetry] zenoh_config; "
                                  "scripts/zenoh_certs.sh writes one, docs/telemetry.md)")
    c.insert_json5("mode", json.dumps(mode or sec.mode))
    c.insert_json5("scouting/multicast/enabled", json.dumps(bool(sec.multicast_scouting)))
    default = zenoh.Config()
    for key, given in (("listen/endpoints", sec.listen), ("connect/endpoints", sec.connect)):
        # zenoh's own default listens on every interface: only endpoints someone wrote are kept
        if given or c.get_json(key) == default.get_json(key):
            c.insert_json5(key, json.dumps(list(given)))
    return c


def open_session(sec: TelemetrySection, mode: str | None = None):
    """An open zenoh session (use as a context manager); ConfigError (exit 2) if zenoh refuses."""
    try:
        import zenoh
    except ImportError:
        raise ConfigError("telemetry: eclipse-zenoh is not installed (pip install 'cableloop[telemetry]')") from None
    conf = zenoh_config(sec, mode)
    try:
        return zenoh.open(conf)
    except Exception as e:  # zenoh.ZError: bad endpoint, port in use, no router reachable in client mode
        raise ConfigError(f"telemetry: cannot open a zenoh session (mode {mode or sec.mode}, listen "
                          f"{list(sec.listen)}, connect {list(sec.connect)}): {e}") from None
