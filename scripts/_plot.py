"""Small line and bar charts drawn with OpenCV, for the scripts' PNG figures.

OpenCV is already a runtime dependency (and works inside Blender's Python), so the figures need
no plotting library; these charts only have to show a few labelled curves and bars legibly.
"""

from __future__ import annotations

import numpy as np

COLORS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
          (140, 86, 75), (227, 119, 194), (127, 127, 127)]  # RGB
_FONT = 0  # cv2.FONT_HERSHEY_SIMPLEX
_INK = (40, 40, 40)
_GRID = (225, 225, 225)


def _bgr(rgb):
    return (int(rgb[2]), int(rgb[1]), int(rgb[0]))


class _Axes:
    """Maps data coordinates to pixels inside a canvas with margins for labels."""

    def __init__(self, image, x_range, y_range, margins=(70, 20, 45, 60)):  # left, right, top, bottom
        self.img = image
        h, w = image.shape[:2]
        self.left, self.right, self.top, self.bottom = margins[0], w - margins[1], margins[2], h - margins[3]
        self.x0, self.x1 = x_range
        self.y0, self.y1 = y_range

    def px(self, x, y):
        u = self.left + (x - self.x0) / (self.x1 - self.x0) * (self.right - self.left)
        v = self.bottom - (y - self.y0) / (self.y1 - self.y0) * (self.bottom - self.top)
        return int(round(u)), int(round(v))

    def frame(self, title, xlabel, ylabel, x_ticks, y_ticks, x_tick_labels=None):
        import cv2

        for k, y in enumerate(y_ticks):
            a, b = self.px(self.x0, y), self.px(self.x1, y)
            cv2.line(self.img, a, b, _GRID, 1)
            cv2.putText(self.img, f"{y:g}", (a[0] - 40, a[1] + 5), _FONT, 0.42, _INK, 1, cv2.LINE_AA)
        labels = x_tick_labels or [f"{x:g}" for x in x_ticks]
        for x, text in zip(x_ticks, labels):
            a = self.px(x, self.y0)
            cv2.line(self.img, a, (a[0], a[1] + 5), _INK, 1)
            size = cv2.getTextSize(text, _FONT, 0.4, 1)[0][0]
            cv2.putText(self.img, text, (a[0] - size // 2, a[1] + 20), _FONT, 0.4, _INK, 1, cv2.LINE_AA)
        cv2.rectangle(self.img, (self.left, self.top), (self.right, self.bottom), _INK, 1)
        w = self.img.shape[1]
        size = cv2.getTextSize(title, _FONT, 0.6, 1)[0][0]
        cv2.putText(self.img, title, ((w - size) // 2, 28), _FONT, 0.6, _INK, 1, cv2.LINE_AA)
        size = cv2.getTextSize(xlabel, _FONT, 0.5, 1)[0][0]
        cv2.putText(self.img, xlabel, ((self.left + self.right - size) // 2, self.bottom + 45), _FONT, 0.5,
                    _INK, 1, cv2.LINE_AA)
        cv2.putText(self.img, ylabel, (8, self.top - 10), _FONT, 0.45, _INK, 1, cv2.LINE_AA)

    def legend(self, names, colors, corner="lower right", avoid=()):
        """Draw the legend box in ``corner``, or with ``corner=None`` in whichever corner covers
        the fewest of the pixel positions ``avoid``."""
        import cv2

        widths = [cv2.getTextSize(n, _FONT, 0.42, 1)[0][0] for n in names]
        box_w, row = max(widths) + 40, 18
        box_h = row * len(names) + 4

        def origin(c):
            return (self.right - box_w - 8 if "right" in c else self.left + 8,
                    self.bottom - box_h - 4 if "lower" in c else self.top + 8)

        if corner is None:
            pts = np.asarray(avoid, dtype=float).reshape(-1, 2)

            def covered(c):
                x0, y0 = origin(c)
                return int(((pts[:, 0] >= x0 - 6) & (pts[:, 0] <= x0 + box_w + 6)
                            & (pts[:, 1] >= y0 - 6) & (pts[:, 1] <= y0 + box_h + 6)).sum())

            corner = min(("lower right", "upper right", "lower left", "upper left"), key=covered)
        x, y = origin(corner)
        cv2.rectangle(self.img, (x, y), (x + box_w, y + row * len(names) + 4), (255, 255, 255), -1)
        cv2.rectangle(self.img, (x, y), (x + box_w, y + row * len(names) + 4), _GRID, 1)
        for k, (name, color) in enumerate(zip(names, colors)):
            yy = y + row * k + 13
            cv2.line(self.img, (x + 6, yy - 4), (x + 28, yy - 4), _bgr(color), 2, cv2.LINE_AA)
            cv2.putText(self.img, name, (x + 34, yy), _FONT, 0.42, _INK, 1, cv2.LINE_AA)


def line_chart(series, *, title, xlabel, ylabel, x_range, y_range, x_ticks, y_ticks,
               x_tick_labels=None, detached_first=False, size=(640, 460)):
    """BGR image of ``series`` = [(name, xs, ys), ...] as lines with dot markers.

    ``detached_first``: the first point of every series is a separate case (a ring, not joined
    to the line). Points are drawn in series order, so later series lie on top; the legend goes
    to the corner with the fewest points.
    """
    import cv2

    img = np.full((size[1], size[0], 3), 255, np.uint8)
    ax = _Axes(img, x_range, y_range)
    ax.frame(title, xlabel, ylabel, x_ticks, y_ticks, x_tick_labels)
    colors = [COLORS[k % len(COLORS)] for k in range(len(series))]
    every = []
    for (name, xs, ys), color in zip(series, colors):
        pts = [ax.px(x, y) for x, y in zip(xs, ys)]
        every += pts
        joined = pts[1:] if detached_first else pts
        for a, b in zip(joined, joined[1:]):
            cv2.line(img, a, b, _bgr(color), 2, cv2.LINE_AA)
            every += [((a[0] + b[0]) // 2, (a[1] + b[1]) // 2)]
        for k, p in enumerate(pts):
            if detached_first and k == 0:
                cv2.circle(img, p, 5, _bgr(color), 2, cv2.LINE_AA)
            else:
                cv2.circle(img, p, 3, _bgr(color), -1, cv2.LINE_AA)
    ax.legend([s[0] for s in series], colors, corner=None, avoid=every)
    return img


def bar_chart(groups, series, *, title, ylabel, y_range, y_ticks, size=(720, 460)):
    """BGR image of grouped bars: ``groups`` names along x, ``series`` = [(name, values), ...]."""
    import cv2

    img = np.full((size[1], size[0], 3), 255, np.uint8)
    n = len(groups)
    ax = _Axes(img, (-0.5, n - 0.5), y_range)
    ax.frame(title, "", ylabel, list(range(n)), y_ticks, list(groups))
    colors = [COLORS[k % len(COLORS)] for k in range(len(series))]
    width = 0.8 / len(series)
    for k, ((name, values), color) in enumerate(zip(series, colors)):
        for g, value in enumerate(values):
            x = g - 0.4 + width * (k + 0.5)
            a = ax.px(x - width * 0.45, max(y_range[0], value))
            b = ax.px(x + width * 0.45, y_range[0])
            cv2.rectangle(img, a, b, _bgr(color), -1)
            text = f"{value:.1f}"
            tw = cv2.getTextSize(text, _FONT, 0.3, 1)[0][0]
            cv2.putText(img, text, ((a[0] + b[0] - tw) // 2, a[1] - 4 - 10 * (k % 2)), _FONT, 0.3, _INK, 1,
                        cv2.LINE_AA)
    ax.legend([s[0] for s in series], colors, corner="upper right")
    return img


def save_side_by_side(path, images):
    """Write ``images`` (BGR, same height) next to each other as one PNG; OSError if unwritable."""
    import cv2

    if not cv2.imwrite(str(path), np.hstack(images)):
        raise OSError(f"could not write image {path}")
