"""Strict JSON for ``--json`` output and telemetry payloads (NaN/inf → null)."""

from __future__ import annotations

import json
import math

__all__ = ["jsonable", "emit"]


def jsonable(x: object) -> object:
    """Strict JSON: NaN/inf become null, numpy values plain numbers, keys strings."""
    if hasattr(x, "tolist"):
        x = x.tolist()
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    return x


def emit(obj: object, as_json: bool, text: str) -> None:
    """Print ``obj`` as one JSON object (NaN → null), or ``text`` for people."""
    if as_json:
        print(json.dumps(jsonable(obj), allow_nan=False, default=float))
    else:
        print(text)
