"""Strict JSON: no NaN or Infinity tokens, which browsers' ``JSON.parse`` rejects; a non-finite
number goes out as null, in every response and stream message."""

from __future__ import annotations

import json
import math
from typing import Any

from fastapi.responses import JSONResponse


def finite(value: Any) -> Any:
    """``value`` with every non-finite float (NaN, ±inf) replaced by None, for strict JSON."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    return value


def to_json(value: Any) -> str:
    """Strict JSON (no NaN or Infinity tokens, which browsers' ``JSON.parse`` rejects)."""
    return json.dumps(finite(value), separators=(",", ":"), allow_nan=False)


class StrictJSONResponse(JSONResponse):
    """JSON without NaN or Infinity tokens: a non-finite number goes out as null."""

    def render(self, content: Any) -> bytes:
        return super().render(finite(content))
