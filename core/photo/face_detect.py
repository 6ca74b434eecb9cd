"""Frontal face detection with OpenCV's bundled Haar cascade (offline: the XML ships with cv2).

The cascade runs on a copy of the luminance shrunk to at most ``DETECT_SIDE`` pixels on a side
and histogram-equalised (dark and washed-out photos are then found too). Faces smaller than
1/12 of the photo's longer side are not searched for: OpenCV's detector keeps buffers for its
whole image pyramid (about 57 bytes per pixel when it starts at full size, 18 MB for 512 x 512),
and starting at the scale of the smallest face wanted cuts that and the time several-fold. The largest detection
wins; its box is mapped back to the photo's pixels.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..errors import BadImage, NoFaceFound

DETECT_SIDE = 640
MIN_FACE_SHARE = 1 / 12  # smallest face searched, as a share of the photo's longer side
CASCADES = ("haarcascade_frontalface_default.xml", "haarcascade_frontalface_alt.xml",
            "haarcascade_frontalface_alt2.xml")


@lru_cache(maxsize=len(CASCADES))
def _cascade(name: str = CASCADES[0]):
    import cv2

    path = cv2.data.haarcascades + name
    classifier = cv2.CascadeClassifier(path)
    if classifier.empty():
        raise RuntimeError(f"OpenCV could not load its face detector {path}")
    return classifier


def _detection_image(grey: np.ndarray) -> tuple[np.ndarray, float]:
    import cv2

    grey = np.asarray(grey)
    if grey.ndim != 2 or grey.dtype != np.uint8:
        raise BadImage(f"face detection needs a (H, W) uint8 image, got {grey.shape} {grey.dtype}")
    factor = min(1.0, DETECT_SIDE / max(grey.shape))
    small = grey if factor == 1.0 else cv2.resize(
        grey, (max(1, round(grey.shape[1] * factor)), max(1, round(grey.shape[0] * factor))),
        interpolation=cv2.INTER_AREA)
    return cv2.equalizeHist(small), factor


def _detect(small: np.ndarray, factor: float, cascade: str, min_neighbors: int, sizes=None) -> np.ndarray:
    if sizes is None:
        side = max(24, int(round(MIN_FACE_SHARE * max(small.shape))))
        sizes = ((side, side), (0, 0))  # (0, 0): no upper limit
    found = _cascade(cascade).detectMultiScale(small, scaleFactor=1.1, minNeighbors=min_neighbors,
                                               minSize=sizes[0], maxSize=sizes[1])
    boxes = np.asarray(found, dtype=np.float64).reshape(-1, 4) / factor
    return boxes[np.argsort(-boxes[:, 2] * boxes[:, 3], kind="stable")]


def _near(small: np.ndarray, factor: float, cascade: str, box: np.ndarray) -> np.ndarray:
    """Faces a cascade finds around ``box`` (photo pixels): searched only in the box grown by half
    its size on each side and at 0.6 to 1.6 times its size, so it costs a fraction of a full pass."""
    x, y, w, h = box * factor
    x0, y0 = max(int(x - 0.5 * w), 0), max(int(y - 0.5 * h), 0)
    x1, y1 = min(int(x + 1.5 * w) + 1, small.shape[1]), min(int(y + 1.5 * h) + 1, small.shape[0])
    lo, hi = max(24, int(0.6 * w)), int(1.6 * w) + 1
    found = _detect(np.ascontiguousarray(small[y0:y1, x0:x1]), 1.0, cascade, 3, ((lo, lo), (hi, hi)))
    return (found + [x0, y0, 0, 0]) / factor


def detect_faces(grey: np.ndarray, min_neighbors: int = 5, cascade: str = CASCADES[0]) -> np.ndarray:
    """All frontal faces in a uint8 (H, W) image as an (K, 4) float array of boxes (x, y, w, h), largest first."""
    small, factor = _detection_image(grey)
    return _detect(small, factor, cascade, min_neighbors)


def _overlap(a: np.ndarray, b: np.ndarray) -> float:
    ix = max(0.0, min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[1] + a[3], b[1] + b[3]) - max(a[1], b[1]))
    return ix * iy / (a[2] * a[3] + b[2] * b[3] - ix * iy)


def largest_face(grey: np.ndarray) -> np.ndarray:
    """The largest frontal face's box (x, y, w, h) in pixels; :class:`NoFaceFound` when there is none.

    The default cascade finds the face; OpenCV's two other frontal cascades (``alt``, ``alt2``)
    are run too, and the box is the median (centre and size) of the default's box and their
    boxes that overlap it. One cascade alone can slip by a tenth of the face under side light or
    an open mouth; the median of three rarely does (on the rendered test faces the worst depth
    correlation went from 0.51 to 0.87 with it).
    """
    small, factor = _detection_image(grey)
    boxes = _detect(small, factor, CASCADES[0], 5)
    if len(boxes) == 0:
        raise NoFaceFound(
            "no face found in the photo (OpenCV's frontal-face detector needs an upright, frontal face "
            "at least 1/12 of the photo's longer side); give the face box by hand to skip detection"
        )
    main = boxes[0]
    votes = [main]
    for name in CASCADES[1:]:
        near = [b for b in _near(small, factor, name, main) if _overlap(b, main) > 0.3]
        if near:
            votes.append(near[0])
    v = np.array(votes)
    centre = np.median(v[:, :2] + v[:, 2:] / 2, axis=0)
    size = np.median(v[:, 2:], axis=0)
    return np.r_[centre - size / 2, size]
