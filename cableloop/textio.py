"""Small input files read whole and safely: bounded in size, strict UTF-8, never binary.

Every file a user hands the commands (configs, plant files, waypoint CSVs) goes through
:func:`read_text`, so a wrong file is one clear ConfigError (exit 2) naming it, never a
traceback or an unbounded read.
"""

from __future__ import annotations

from pathlib import Path

from cableloop.errors import ConfigError

__all__ = ["read_text"]


def read_text(path: str | Path, *, label: str, kind: str, form: str, limit: int) -> str:
    """The text of ``path`` (a UTF-8 BOM dropped). ConfigError starting with ``label`` if it
    cannot be read, is larger than ``limit`` bytes, is not UTF-8 or holds NUL bytes; ``kind``
    names what the file is (``"config"``), ``form`` what it must be (``"a UTF-8 TOML file"``)."""
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > limit:
            raise ConfigError(f"{label}: {size} bytes, larger than any {kind} (limit {limit} bytes)")
        raw = p.read_bytes()
    except OSError as e:
        raise ConfigError(f"{label}: cannot read {kind} ({e.strerror})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ConfigError(f"{label}: not UTF-8 text (byte {e.start}: {raw[e.start:e.start + 1]!r}); "
                          f"a {kind} is {form}") from None
    if "\x00" in text:
        raise ConfigError(f"{label}: binary data (NUL bytes); a {kind} is {form}")
    return text
