"""Photos in: a file path or an array becomes an RGB image of bounded size, composited on black.

Pixels keep their integer type (uint8 / uint16) or float32 in [0, 1]; nothing is converted to
float at full resolution, so a large photo costs what its decoded pixels cost. A file whose
header announces more than ``max_side`` pixels on a side is decoded at 1/2, 1/4 or 1/8 size
(``cv2.IMREAD_REDUCED_*``, the largest that keeps ``max_side / 2``): libjpeg scales while
decoding, so a 10,000 x 10,000 JPEG needs about 10 MB; OpenCV's PNG decoder decodes at full size first and then shrinks (about 300 MB for
10,000 x 10,000 RGB, freed before the function returns). Anything still larger than
``max_side`` is shrunk with area averaging right after decoding.

EXIF orientation is honoured for images OpenCV reads in colour mode (JPEG, TIFF, WebP, PNG
without alpha). PNGs with an alpha channel are read unchanged (OpenCV then ignores EXIF) and
composited on black.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass

import numpy as np

from ..errors import BadImage

MAX_SIDE = 2048
MIN_SIDE = 24  # the smallest face the Haar cascade can find is 24 x 24
_REDUCED = {2: "IMREAD_REDUCED_COLOR_2", 4: "IMREAD_REDUCED_COLOR_4", 8: "IMREAD_REDUCED_COLOR_8"}


@dataclass(frozen=True)
class Photo:
    """An RGB photo: ``pixels`` (H, W, 3) uint8 / uint16 / float32, ``scale`` = pixels per source pixel."""

    pixels: np.ndarray
    source_size: tuple[int, int]  # (width, height) of the file or array given
    scale: float

    @property
    def max_value(self) -> float:
        return {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0}.get(self.pixels.dtype, 1.0)

    def grey8(self) -> np.ndarray:
        """(H, W) uint8 luminance (Rec. 601 weights on the stored, display-encoded values)."""
        import cv2

        px = self.pixels
        if px.dtype != np.uint8:
            px = np.clip(px.astype(np.float32) * (255.0 / self.max_value) + 0.5, 0, 255).astype(np.uint8)
        return cv2.cvtColor(px, cv2.COLOR_RGB2GRAY)


def load_photo(source, max_side: int = MAX_SIDE) -> Photo:
    """A :class:`Photo` from a path (str / PathLike) or an (H, W), (H, W, 3) RGB or (H, W, 4) RGBA array.

    Arrays may be uint8, uint16 or float in [0, 1]. ValueError for a missing, empty or
    undecodable file, a wrong array shape or type, or an image smaller than 24 x 24 pixels.
    """
    if isinstance(source, (str, os.PathLike)):
        pixels, source_size, scale = _read_file(os.fspath(source), max_side)
    else:
        pixels = _checked_array(source)
        source_size = (pixels.shape[1], pixels.shape[0])
        scale = 1.0
    rgb = _to_rgb(pixels)
    h, w = rgb.shape[:2]
    if min(w, h) < MIN_SIDE:
        raise BadImage(f"image is {source_size[0]} x {source_size[1]} pixels; a face needs at least "
                         f"{MIN_SIDE} x {MIN_SIDE}")
    if max(w, h) > max_side:
        rgb, scale = _shrink(rgb, max_side / max(w, h)), scale * max_side / max(w, h)
    return Photo(pixels=rgb, source_size=source_size, scale=float(scale))


def image_header(path: str) -> tuple[str, int, int, bool] | None:
    """``(format, width, height, has_alpha)`` read from a PNG or JPEG header; None for other formats.

    Reads at most a few kilobytes, so the decode mode can be chosen before decoding.
    """
    with open(path, "rb") as fh:
        head = fh.read(32)
        if head.startswith(b"\x89PNG\r\n\x1a\n") and head[12:16] == b"IHDR":
            width, height, _depth, colour = struct.unpack(">IIBB", head[16:26])
            return "png", width, height, colour in (4, 6)
        if head.startswith(b"\xff\xd8"):
            fh.seek(2)
            return _jpeg_size(fh)
    return None


def _jpeg_size(fh):
    while True:
        marker = fh.read(2)
        if len(marker) < 2 or marker[0] != 0xFF:
            return None
        code = marker[1]
        if code in (0xD8, 0x01) or 0xD0 <= code <= 0xD7:
            continue
        length_bytes = fh.read(2)
        if len(length_bytes) < 2:
            return None
        length = struct.unpack(">H", length_bytes)[0]
        if 0xC0 <= code <= 0xCF and code not in (0xC4, 0xC8, 0xCC):  # start of frame
            data = fh.read(5)
            if len(data) < 5:
                return None
            height, width = struct.unpack(">HH", data[1:5])
            return "jpeg", width, height, False
        fh.seek(length - 2, os.SEEK_CUR)


def _read_file(path: str, max_side: int):
    import cv2

    if not os.path.exists(path):
        raise BadImage(f"image file not found: {path}")
    if not os.path.isfile(path):
        raise BadImage(f"not a file: {path}")
    if os.path.getsize(path) == 0:
        raise BadImage(f"image file is empty: {path}")
    header = image_header(path)
    if header is not None and header[0] == "png":
        _check_png_complete(path)  # else libpng prints "Read Error" on stderr before OpenCV gives up
    flags = cv2.IMREAD_UNCHANGED
    factor = 1
    if header is not None and not header[3]:
        side = max(header[1], header[2])
        while factor < 8 and side / (2 * factor) >= max_side / 2:
            factor *= 2
        flags = getattr(cv2, _REDUCED[factor]) | cv2.IMREAD_ANYDEPTH if factor > 1 else \
            cv2.IMREAD_COLOR | cv2.IMREAD_ANYDEPTH
    data = cv2.imread(path, flags)
    if data is None:
        raise BadImage(f"cannot decode image (not a picture OpenCV can read, or corrupt): {path}")
    if data.ndim == 3 and data.shape[2] >= 3:  # OpenCV's BGR(A) -> RGB(A)
        data = data[:, :, [2, 1, 0] + ([3] if data.shape[2] == 4 else [])]
    data = _checked_array(data)
    decoded = (data.shape[1], data.shape[0])
    if header is None:
        return data, decoded, 1.0
    source_size = (header[1], header[2])
    if abs(decoded[0] * factor - header[1]) > factor:  # EXIF turned it by 90 degrees
        source_size = (header[2], header[1])
    return data, source_size, decoded[0] / source_size[0]


def _check_png_complete(path: str) -> None:
    """ValueError when the PNG's chunks run past the end of the file or it has no IEND chunk
    (a truncated download or copy); reads only the chunk headers."""
    size = os.path.getsize(path)
    with open(path, "rb") as fh:
        at = 8
        while at + 8 <= size:
            fh.seek(at)
            length, kind = struct.unpack(">I4s", fh.read(8))
            at += 12 + length
            if kind == b"IEND":
                return
        raise BadImage(f"truncated PNG: {path} ends after {size} bytes, inside its image data "
                         f"(a chunk needs {at - size} more); the file is incomplete")


def _checked_array(source) -> np.ndarray:
    arr = np.asarray(source)
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if arr.ndim not in (2, 3) or (arr.ndim == 3 and arr.shape[2] not in (3, 4)):
        raise BadImage(f"image array must be (H, W), (H, W, 3) or (H, W, 4), got shape {arr.shape}")
    if arr.dtype == bool or not (arr.dtype in (np.uint8, np.uint16) or np.issubdtype(arr.dtype, np.floating)):
        raise BadImage(f"image array must be uint8, uint16 or float in [0, 1], got {arr.dtype}")
    if np.issubdtype(arr.dtype, np.floating):
        if arr.size and not np.isfinite(arr).all():
            raise BadImage("image array has NaN or infinite values")
        arr = np.clip(arr, 0.0, 1.0).astype(np.float32, copy=False)
    return arr


def _to_rgb(pixels: np.ndarray) -> np.ndarray:
    """(H, W, 3) RGB of the same dtype; grey replicated, alpha composited on black."""
    if pixels.ndim == 2:
        return np.repeat(pixels[:, :, None], 3, axis=2)
    if pixels.shape[2] == 3:
        return pixels
    rgb, alpha = pixels[:, :, :3], pixels[:, :, 3:4]
    if pixels.dtype == np.float32:
        return rgb * alpha
    peak = np.iinfo(pixels.dtype).max
    wide = np.uint32 if pixels.dtype == np.uint16 else np.uint16
    return ((rgb.astype(wide) * alpha + peak // 2) // peak).astype(pixels.dtype)


def _shrink(rgb: np.ndarray, factor: float) -> np.ndarray:
    import cv2

    size = (max(1, round(rgb.shape[1] * factor)), max(1, round(rgb.shape[0] * factor)))
    return cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)


def capture_frame(camera_index: int = 0, warmup_frames: int = 5) -> np.ndarray:
    """One RGB uint8 frame from a camera through OpenCV; ValueError when there is no camera.

    The first frames of many webcams are dark while exposure settles, so ``warmup_frames``
    are read and dropped first.
    """
    import cv2

    quiet = hasattr(cv2, "setLogLevel") and hasattr(cv2, "getLogLevel")  # else a warning per backend tried
    level = cv2.getLogLevel() if quiet else None
    if quiet:
        cv2.setLogLevel(0)  # silent
    capture = cv2.VideoCapture(int(camera_index))
    try:
        if not capture.isOpened():
            raise ValueError(f"no camera found (OpenCV could not open camera {camera_index})")
        frame = None
        for _ in range(max(0, warmup_frames) + 1):
            ok, image = capture.read()
            if ok and image is not None:
                frame = image
        if frame is None:
            raise ValueError(f"camera {camera_index} opened but gave no picture")
        return np.ascontiguousarray(frame[:, :, ::-1])
    finally:
        capture.release()
        if quiet:
            cv2.setLogLevel(level)
