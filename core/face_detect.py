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

DETECT_SIDE = 640
MIN_FACE_SHARE = 1 / 12  # smallest face searched, as a share of the photo's longer side
CASCADE = "haarcascade_frontalface_default.xml"


class NoFaceFound(ValueError):
    """The detector found no frontal face in the photo."""


@lru_cache(maxsize=1)
def _cascade():
    import cv2

    path = cv2.data.haarcascades + CASCADE
    classifier = cv2.CascadeClassifier(path)
    if classifier.empty():
        raise RuntimeError(f"OpenCV could not load its face detector {path}")
    return classifier


def detect_faces(grey: np.ndarray, min_neighbors: int = 5) -> np.ndarray:
    """All frontal faces in a uint8 (H, W) image as an (K, 4) float array of boxes (x, y, w, h), largest first."""
    import cv2

    grey = np.asarray(grey)
    if grey.ndim != 2 or grey.dtype != np.uint8:
        raise ValueError(f"face detection needs a (H, W) uint8 image, got {grey.shape} {grey.dtype}")
    factor = min(1.0, DETECT_SIDE / max(grey.shape))
    small = grey if factor == 1.0 else cv2.resize(
        grey, (max(1, round(grey.shape[1] * factor)), max(1, round(grey.shape[0] * factor))),
        interpolation=cv2.INTER_AREA)
    small = cv2.equalizeHist(small)
    side = max(24, int(round(MIN_FACE_SHARE * max(small.shape))))
    found = _cascade().detectMultiScale(small, scaleFactor=1.1, minNeighbors=min_neighbors, minSize=(side, side))
    boxes = np.asarray(found, dtype=np.float64).reshape(-1, 4) / factor
    return boxes[np.argsort(-boxes[:, 2] * boxes[:, 3], kind="stable")]


def largest_face(grey: np.ndarray) -> np.ndarray:
    """The largest frontal face's box (x, y, w, h) in pixels; :class:`NoFaceFound` when there is none."""
    boxes = detect_faces(grey)
    if len(boxes) == 0:
        raise NoFaceFound(
            "no face found in the photo (OpenCV's frontal-face detector needs an upright, frontal face "
            "at least 1/12 of the photo's longer side); give the face box by hand to skip detection"
        )
    return boxes[0]
