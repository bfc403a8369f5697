"""Checks of a rendered matplotlib figure that the tests of every figure share: no text
over other text or outside the figure, no legend over a panel."""

from __future__ import annotations

import math

import numpy as np
from matplotlib.text import Text


def _quad(text: Text, renderer) -> np.ndarray:
    """The corners (4, 2) of a text's box as drawn, rotated with it, display pixels."""
    box = text.get_window_extent(renderer)
    angle = text.get_rotation()
    text.set_rotation(0)
    flat = text.get_window_extent(renderer)
    text.set_rotation(angle)
    w, h = flat.width / 2, flat.height / 2
    a = math.radians(angle)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    corners = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) @ rot.T
    return corners + [(box.x0 + box.x1) / 2, (box.y0 + box.y1) / 2]


def _overlap(p: np.ndarray, q: np.ndarray, tol: float = 0.5) -> bool:
    """Whether two convex quads overlap by more than ``tol`` pixels (separating axes)."""
    for poly in (p, q):
        for k in range(4):
            edge = poly[(k + 1) % 4] - poly[k]
            axis = np.array([-edge[1], edge[0]])
            n = np.hypot(*axis)
            if n == 0:
                continue
            axis /= n
            a, b = p @ axis, q @ axis
            if a.max() - tol <= b.min() or b.max() - tol <= a.min():
                return False
    return True


def assert_text_apart(fig) -> None:
    """Render ``fig``; every visible, non-empty text lies inside the figure and over no
    other text; no legend covers a panel."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)  # (a closed figure has lost its canvas)
    canvas.draw()
    r = canvas.get_renderer()
    width, height = canvas.get_width_height()
    texts = [t for t in fig.findobj(Text) if t.get_visible() and t.get_text().strip()]
    texts = [t for t in texts if not (t.axes is not None and not t.axes.get_visible())]
    undrawn = set()  # the labels of ticks outside the view limits (not drawn)
    for ax in fig.axes:
        for axis, lim in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim())):
            lo, hi = sorted(lim)
            for tick in axis.get_major_ticks():
                if not lo - 1e-9 * (hi - lo) <= tick.get_loc() <= hi + 1e-9 * (hi - lo):
                    undrawn.update((id(tick.label1), id(tick.label2)))
    texts = [t for t in texts if id(t) not in undrawn]
    quads = [(t, _quad(t, r)) for t in texts]
    for t, q in quads:
        assert q[:, 0].min() >= -0.5 and q[:, 0].max() <= width + 0.5, t.get_text()
        assert q[:, 1].min() >= -0.5 and q[:, 1].max() <= height + 0.5, t.get_text()
    for i, (t, p) in enumerate(quads):
        for u, q in quads[:i]:
            assert not _overlap(p, q), f"{t.get_text()!r} overlaps {u.get_text()!r}"
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    assert legends, "no legend"
    for leg in legends:
        lb = leg.get_window_extent(r)
        for ax in fig.axes:
            if ax.get_visible() and leg.axes is not ax:
                assert not lb.overlaps(ax.get_window_extent(r)), "a legend covers a panel"
