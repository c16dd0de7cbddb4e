"""The evaluation report as one self-contained HTML page (``evaluate --html FILE``).

The page needs nothing but a browser: no external URL, no CDN, no fetch. Styling is inline CSS,
charts are inline SVG drawn here in Python, example images are base64 PNG ``data:`` URIs, and a
small inline vanilla script only adds drag-to-rotate to the 3-D camera layout (without
JavaScript the layout still shows as a fixed oblique picture).

It is written for a reader who knows nothing of ROS: a headline says which camera view wins,
by how much against a camera picked at random and the generic whole-scene view, and how honest
that figure is; then per-view accuracy bars per detector, the comparison of static / active /
fallback / oracle selection, how often each view was chosen, where the cameras are (coloured
by accuracy) and what they see, and, for the discriminative forest, where in the image it looks
(its heat maps over the example thumbnails, ``report["heatmaps"]``).

Input is a ``viewsel.report/1`` dict (see :func:`viewsel_ros.training.evaluate`), optionally
with the ``active`` and ``mode`` sections of active viewpoint selection; every section the
report lacks is left out with a short note instead.

The package, one concept a module: :mod:`.page` (the page around the sections, :func:`render_html`,
:func:`write_html`), :mod:`.sections` (the sections below the headline), :mod:`.poses3d` (the 3-D
camera layout), :mod:`.reliability` (the reliability diagrams of the verdicts' confidences), :mod:`.svg`
(the chart kit), :mod:`.results` (the report dict as the page reads it),
:mod:`.images` (embedded thumbnails), :mod:`.colours` and :mod:`.formatting`; the stylesheet and the
script are the package's data files ``report.css`` and ``report.js``.
"""

from viewsel_ros.viz.report.images import MAX_THUMB
from viewsel_ros.viz.report.page import render_html, write_html

__all__ = ["MAX_THUMB", "render_html", "write_html"]
