"""Face and eye detection with OpenCV's bundled Haar cascades (offline: the XMLs ship with cv2).

The cascades run on a copy of the luminance shrunk to at most ``DETECT_SIDE`` pixels on a side
and equalised tile by tile (CLAHE: dark, washed-out and side-lit photos are then found too). Faces
smaller than 1/12 of the photo's longer side are not searched for: OpenCV's detector keeps buffers
for its whole image pyramid (about 57 bytes per pixel when it starts at full size, 18 MB for
512 x 512), and starting at the scale of the smallest face wanted cuts that and the time
several-fold. ``face_groups`` pools the three frontal cascades, ``eye_pair`` finds the eyes in a
face box, ``looks_like_profile`` asks the profile cascade; ``largest_face`` is the older
single-face entry (the default cascade's largest face, centred by the other two).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..errors import BadImage, NoFaceFound

DETECT_SIDE = 640
# Contrast-limited local equalisation (CLAHE, 8 x 8 tiles) before detection: a global histogram
# equalisation leaves a face under a 45-degree side light with one dark half, and the cascades
# then find the lit half only (on the development renders: a half-face box, r 0.31).
CLAHE_CLIP = 2.0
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
    return cv2.createCLAHE(CLAHE_CLIP, (8, 8)).apply(small), factor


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


# Eye cascades: the plain one and the one trained with glasses find different eyes (a squint,
# a lid in shadow); their detections are pooled.
EYE_CASCADES = ("haarcascade_eye.xml", "haarcascade_eye_tree_eyeglasses.xml")
EYE_SEARCH_SIDE = 200  # the face box is searched for eyes at this width (pixels)


def eye_pair(grey: np.ndarray, box) -> np.ndarray | None:
    """The centres (2, 2) of the eye on the image's left and the one on its right (x, y photo
    pixels) inside a face box, or None when the cascades do not find one on each side.

    Both eye cascades search the box's top 60 % at ``EYE_SEARCH_SIDE`` pixels wide; a candidate
    counts when it lies 15-55 % down the box. Per side the candidate nearest the usual eye
    position (30 % / 70 % across, 40 % down) is taken, averaged with the others within 8 % of the
    box width of it; the pair must be about level (within 12 % of the box) and 25-70 % of the
    box width apart. (A search beyond the box, for boxes a side light pulls off the face, found
    brows for eyes more often than it rescued a face.)
    """
    import cv2

    x, y, w, h = (float(b) for b in box)
    x0, y0 = max(int(x), 0), max(int(y), 0)
    x1, y1 = min(int(x + w) + 1, grey.shape[1]), min(int(y + 0.6 * h) + 1, grey.shape[0])
    if x1 - x0 < 16 or y1 - y0 < 16:
        return None
    k = EYE_SEARCH_SIDE / w
    sub = cv2.resize(np.ascontiguousarray(grey[y0:y1, x0:x1]), (max(1, round((x1 - x0) * k)),
                     max(1, round((y1 - y0) * k))), interpolation=cv2.INTER_AREA if k < 1 else cv2.INTER_LINEAR)
    sub = cv2.createCLAHE(CLAHE_CLIP, (4, 4)).apply(sub)
    lo, hi = int(0.08 * EYE_SEARCH_SIDE), int(0.4 * EYE_SEARCH_SIDE)
    boxes = np.vstack([np.asarray(_cascade(name).detectMultiScale(sub, scaleFactor=1.05, minNeighbors=3,
                                                                  minSize=(lo, lo), maxSize=(hi, hi)),
                                  float).reshape(-1, 4) for name in EYE_CASCADES])
    if not len(boxes):
        return None
    centres = np.c_[(boxes[:, 0] + boxes[:, 2] / 2) / k + x0 - x, (boxes[:, 1] + boxes[:, 3] / 2) / k + y0 - y] / w
    centres = centres[(centres[:, 1] > 0.15) & (centres[:, 1] < 0.55)]
    pair = []
    for side, expected in ((centres[:, 0] < 0.5, (0.3, 0.4)), (centres[:, 0] >= 0.5, (0.7, 0.4))):
        cands = centres[side]
        if not len(cands):
            return None
        best = cands[np.argmin(np.hypot(*(cands - expected).T))]
        pair.append(cands[np.hypot(*(cands - best).T) < 0.08].mean(axis=0))
    left, right = pair
    if abs(right[1] - left[1]) > 0.12 or not 0.25 <= right[0] - left[0] <= 0.7:
        return None
    return np.array([left, right]) * w + [x, y]


def looks_like_profile(grey: np.ndarray, box) -> bool:
    """True when OpenCV's profile cascade (either way round) finds a face over most of ``box``."""
    import cv2

    small, factor = _detection_image(grey)
    b = np.asarray(box, float) * factor
    x0, y0 = max(int(b[0] - 0.3 * b[2]), 0), max(int(b[1] - 0.3 * b[3]), 0)
    x1, y1 = min(int(b[0] + 1.3 * b[2]) + 1, small.shape[1]), min(int(b[1] + 1.3 * b[3]) + 1, small.shape[0])
    region = np.ascontiguousarray(small[y0:y1, x0:x1])
    lo, hi = max(24, int(0.6 * b[2])), int(1.8 * b[2]) + 1
    profile = _cascade("haarcascade_profileface.xml")
    for image, flip in ((region, False), (np.ascontiguousarray(region[:, ::-1]), True)):
        for fx, fy, fw, fh in np.asarray(profile.detectMultiScale(image, 1.1, 4, minSize=(lo, lo), maxSize=(hi, hi)),
                                         float).reshape(-1, 4):
            if flip:
                fx = image.shape[1] - fx - fw
            if _overlap(np.array([fx + x0, fy + y0, fw, fh]), b) > 0.4:
                return True
    return False


def _inside(box: np.ndarray, bigger: np.ndarray) -> bool:
    """``box``'s centre lies in ``bigger`` and ``box`` is smaller (a detection of a face's part)."""
    cx, cy = box[0] + box[2] / 2, box[1] + box[3] / 2
    return bool(box[2] < bigger[2] and bigger[0] < cx < bigger[0] + bigger[2]
                and bigger[1] < cy < bigger[1] + bigger[3])


def face_groups(grey: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frontal faces (K, 4) largest first and how many of OpenCV's three frontal cascades found
    each (K,): the detections are grouped by overlap (largest first, at most one per cascade in a
    group), a group gives the median of its boxes (centre and size), and a group centred inside a
    larger one (an eye or a cheek taken for a face) is dropped. :class:`NoFaceFound` when no
    cascade finds a face."""
    small, factor = _detection_image(grey)
    found = [(b, k) for k, name in enumerate(CASCADES) for b in _detect(small, factor, name, 5)]
    if not found:
        raise NoFaceFound(
            "no face found in the photo (OpenCV's frontal-face detectors need an upright, frontal face "
            "at least 1/12 of the photo's longer side); give the face box by hand to skip detection"
        )
    found.sort(key=lambda item: (-item[0][2] * item[0][3], item[1]))
    used = [False] * len(found)
    faces, votes = [], []
    for i, (seed, _) in enumerate(found):
        if used[i]:
            continue
        group = {}
        for j, (box, k) in enumerate(found):
            if not used[j] and k not in group and _overlap(box, seed) > 0.3:
                group[k], used[j] = box, True
        v = np.array(list(group.values()))
        centre = np.median(v[:, :2] + v[:, 2:] / 2, axis=0)
        size = np.median(v[:, 2:], axis=0)
        face = np.r_[centre - size / 2, size]
        if not any(_inside(face, bigger) for bigger in faces):
            faces.append(face)
            votes.append(len(group))
    faces, votes = np.array(faces), np.array(votes)
    order = np.argsort(-faces[:, 2] * faces[:, 3], kind="stable")
    return faces[order], votes[order]


def release_detectors() -> None:
    """Drop the loaded cascades (about 3 MB each, six of them after ``find_faces``): a one-shot run
    (the script) frees them before the depth stage; the add-on keeps them (reloading costs ~0.3 s)."""
    _cascade.cache_clear()
