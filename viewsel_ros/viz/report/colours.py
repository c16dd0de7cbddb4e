"""The page's accuracy colours: viridis, the most accurate view the darkest."""

from __future__ import annotations

from collections.abc import Sequence

# viridis, sampled; accuracies are mapped so that the best view is the darkest
_VIRIDIS = ((0.0, (68, 1, 84)), (0.125, (71, 44, 122)), (0.25, (59, 81, 139)), (0.375, (44, 113, 142)),
            (0.5, (33, 144, 141)), (0.625, (39, 173, 129)), (0.75, (92, 200, 99)), (0.875, (170, 220, 50)),
            (1.0, (253, 231, 37)))
LIGHTEST = 0.9  # the worst view gets viridis(0.9), light but still visible on white


def viridis(t: float) -> str:
    """viridis(t) as ``#rrggbb``, t in [0, 1]."""
    t = min(1.0, max(0.0, t))
    for (t0, c0), (t1, c1) in zip(_VIRIDIS, _VIRIDIS[1:]):
        if t <= t1:
            u = (t - t0) / (t1 - t0)
            return "#" + "".join(f"{round(a + (b - a) * u):02x}" for a, b in zip(c0, c1))
    return "#fde725"


class AccuracyScale:
    """Accuracy → colour: the view with the highest accuracy is the darkest."""

    def __init__(self, values: Sequence[float]) -> None:
        vals = [v for v in values if v is not None]
        lo, hi = (min(vals), max(vals)) if vals else (0.0, 1.0)
        if hi - lo < 1e-9:
            lo, hi = lo - 0.05, hi + 0.05
        self.lo, self.hi = lo, hi

    def __call__(self, value: float | None) -> str:
        if value is None:
            return "#bbbbbb"
        u = (value - self.lo) / (self.hi - self.lo)
        return viridis(LIGHTEST * (1.0 - u))
