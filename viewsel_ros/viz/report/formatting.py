"""How the page writes values: HTML escaping, accuracies as percentages, SVG pixel coordinates."""

from __future__ import annotations

import html
import math
from typing import Any


def esc(value: Any) -> str:
    """HTML-escape any value (quotes too, so it is safe in attributes)."""
    return html.escape(str(value), quote=True)


def pct(value: Any) -> str:
    """An accuracy in [0, 1] as ``"97.2 %"`` (one decimal), or an en dash if unknown."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "–"
    if not math.isfinite(v):
        return "–"
    return f"{100.0 * v:.1f} %"


def pct_pts(value: Any) -> str:
    """A standard deviation of an accuracy, in percentage points: ``"0.8"``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "–"
    return f"{100.0 * v:.1f}" if math.isfinite(v) else "–"


def num(value: Any) -> float | None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def px(x: float) -> str:
    """A pixel coordinate for SVG."""
    return f"{x:.1f}"


def span(text: str, cls: str = "num") -> str:
    return f'<span class="{cls}">{esc(text)}</span>'
