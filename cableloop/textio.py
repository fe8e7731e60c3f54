"""Small input files read whole and safely: bounded in size, strict UTF-8, never binary.

Every file a user hands the commands (configs, plant files, waypoint CSVs) goes through
:func:`read_text`, so a wrong file is one clear ConfigError (exit 2) naming it, never a
traceback or an unbounded read.
"""

from __future__ import annotations

from pathlib import Path

from cableloop.errors import ConfigError

__all__ = ["read_text", "read_csv_numbers"]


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


def read_csv_numbers(path: str | Path, *, label: str, kind: str, headers: list[list[str]], limit: int
                     ) -> tuple[list[str], list[list[float]]]:
    """A CSV of finite numbers under one of ``headers``: the header found and the rows (blank lines
    skipped). ConfigError starting with ``label`` naming the header or the line that is wrong."""
    import csv
    import io
    import math

    want = " or ".join(",".join(h) for h in headers)
    text = read_text(path, label=label, kind=kind, form=f"a UTF-8 CSV with the header {want}", limit=limit)
    rows = list(csv.reader(io.StringIO(text, newline="")))
    head = [c.strip() for c in rows[0]] if rows else []
    if head not in headers:
        raise ConfigError(f"{label}: expected the header {want}")
    data = []
    for i, r in enumerate(rows[1:], start=2):
        if not r or all(not c.strip() for c in r):
            continue
        try:
            vals = [float(c) for c in r]
        except ValueError:
            raise ConfigError(f"{label}: line {i}: expected {len(head)} numbers, got {r}") from None
        if len(vals) != len(head) or not all(math.isfinite(v) for v in vals):
            raise ConfigError(f"{label}: line {i}: expected {len(head)} finite numbers, got {r}")
        data.append(vals)
    return head, data
