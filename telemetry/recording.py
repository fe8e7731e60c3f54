"""Telemetry recordings: JSONL (one ``{rx, key, payload}`` per line) or MCAP, chosen by suffix.

MCAP (the ``mcap`` package, optional extra ``cableloop[foxglove]``): one channel per zenoh key
(topic = the key), JSON messages with a JSON Schema per kind (:mod:`telemetry.jsonschema`), so
Foxglove and PlotJuggler open a recording with typed fields. Each message's ``log_time`` is the
receive time (ns, Unix; never decreasing within a file), its ``publish_time`` the sample's own
``wall`` stamp when it has one. :func:`read_recording` reads either format for ``replay``.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Protocol

from cableloop.errors import ConfigError
from cableloop.telemetry.jsonschema import kind_of, schema_bytes, schema_name

__all__ = ["Row", "RecordingWriter", "JsonlWriter", "McapWriter", "open_writer", "read_recording", "FORMATS",
           "need_mcap"]

FORMATS = (".jsonl", ".mcap")
MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True)
class Row:
    """One recorded sample: ``rx`` Unix s it was received, its zenoh key, its payload bytes."""

    rx: float
    key: str
    payload: bytes


class RecordingWriter(Protocol):
    def write(self, key: str, payload: bytes) -> None: ...
    def close(self) -> None: ...


def need_mcap() -> Any:
    """The ``mcap`` package, or ConfigError (exit 2) saying how to get it."""
    try:
        import mcap.reader  # noqa: F401
        import mcap.writer  # noqa: F401
    except ImportError:
        raise ConfigError("MCAP needs the mcap package: pip install 'cableloop[foxglove]'") from None
    import mcap

    return mcap


def _wall_ns(payload: bytes) -> int | None:
    try:
        w = json.loads(payload).get("wall")
    except (ValueError, AttributeError):
        return None
    return int(w * 1e9) if isinstance(w, int | float) and 0 <= w < 1e11 else None


class JsonlWriter:
    """Line-buffered JSONL (a full disk shows at the sample that hit it)."""

    def __init__(self, path: str | Path) -> None:
        self._fh: IO[str] = open(path, "w", buffering=1)

    def write(self, key: str, payload: bytes) -> None:
        self._fh.write(json.dumps({"rx": time.time(), "key": key, "payload": payload.decode("utf-8", "replace")})
                       + "\n")

    def close(self) -> None:
        self._fh.close()


class McapWriter:
    """MCAP with a channel per key and a JSON Schema per kind; thread-safe (zenoh callbacks)."""

    def __init__(self, path: str | Path, *, library: str = "cableloop") -> None:
        from mcap.writer import Writer

        need_mcap()
        self._fh = open(path, "wb")
        self._w = Writer(self._fh)
        self._w.start(profile="", library=library)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self._last = 0
        self._lock = threading.Lock()

    def channel(self, topic: str, kind: str, schema: bytes | None = None, name: str | None = None) -> int:
        """The channel id of ``topic`` (registered with ``kind``'s schema at first use)."""
        ch = self._channels.get(topic)
        if ch is None:
            sname = name or schema_name(kind)
            sid = self._schemas.get(sname)
            if sid is None:
                sid = self._schemas[sname] = self._w.register_schema(sname, "jsonschema", schema or schema_bytes(kind))
            ch = self._channels[topic] = self._w.register_channel(topic, "json", sid)
        return ch

    def add(self, channel: int, log_time_ns: int, payload: bytes, publish_time_ns: int | None = None) -> None:
        with self._lock:
            self._add(channel, log_time_ns, payload, publish_time_ns)

    def _add(self, channel: int, log_time_ns: int, payload: bytes, publish_time_ns: int | None) -> None:
        self._last = max(self._last, log_time_ns)  # log times never go back within the file
        seq = self._seq.get(channel, 0) + 1
        self._seq[channel] = seq
        self._w.add_message(channel, self._last, payload, self._last if publish_time_ns is None else publish_time_ns,
                            seq)

    def write(self, key: str, payload: bytes) -> None:
        wall = _wall_ns(payload)  # parsed outside the lock
        with self._lock:
            self._add(self.channel(key, kind_of(key)), time.time_ns(), payload, wall)

    def close(self) -> None:
        with self._lock:
            self._w.finish()
            self._fh.close()


def open_writer(path: str | Path) -> JsonlWriter | McapWriter:
    """A writer for ``path``'s format (``.mcap`` or else JSONL); ConfigError if it cannot be created."""
    suffix = Path(path).suffix.lower()
    if suffix == ".mcap":
        need_mcap()
    try:
        return McapWriter(path) if suffix == ".mcap" else JsonlWriter(path)
    except OSError as e:
        raise ConfigError(f"{path}: cannot write the recording ({e.strerror})") from None


def read_recording(path: str | Path) -> Iterator[Row]:
    """The rows of a JSONL or MCAP recording (told apart by content, not name); ConfigError on
    anything unreadable."""
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            head = fh.read(len(MCAP_MAGIC))
    except OSError as e:
        raise ConfigError(f"replay: cannot read {path}: {e.strerror}") from None
    if head == MCAP_MAGIC:
        yield from _read_mcap(p)
        return
    try:
        lines = p.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"replay: cannot read {path}: {e}") from None
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            r = json.loads(line)
            yield Row(float(r["rx"]), str(r["key"]), str(r["payload"]).encode())
        except (ValueError, KeyError, TypeError) as e:
            raise ConfigError(f"replay: {path} line {n}: not a recording row ({e})") from None


def _read_mcap(p: Path) -> Iterator[Row]:
    need_mcap()
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    with open(p, "rb") as fh:
        try:
            for _schema, ch, msg in make_reader(fh).iter_messages(log_time_order=True):
                yield Row(msg.log_time / 1e9, ch.topic, bytes(msg.data))
        except (McapError, ValueError, EOFError) as e:
            raise ConfigError(f"replay: {p}: not a complete MCAP file ({e})") from None
