"""I420 terms of the HUD's translucent panel: ``out = scene * keep / 255 + ink`` plane by plane."""

from __future__ import annotations

import functools

import cv2
import numpy as np

from ..io.yuv import YUV_OFFSET, yuv_colour

# Y, U, V of a BGR colour without their offsets (rows), for B, G, R (columns)
_YUV_OF_BGR = np.array([[c - o for c, o in zip(yuv_colour(e), YUV_OFFSET)] for e in np.eye(3)], np.float32).T
# (o + linear) of B, G, R as a 3x4 affine: OpenCV transforms 3 channels to 3 with SIMD,
# to 1 or 2 channels ~3-8x slower
_INK_TO_YUV = np.hstack([_YUV_OF_BGR, np.array(YUV_OFFSET, np.float32)[:, None]]).astype(np.float32)


@functools.lru_cache(maxsize=4)
def _offset_lut(offset: float) -> np.ndarray:
    """``round(k * offset / 255)`` for k = 0..255."""
    return np.round(np.arange(256) * offset / 255.0).astype(np.uint8)


def blend_planes(ink: np.ndarray, keep: np.ndarray, half_size: tuple[int, int]):
    """Per-plane terms of a translucent overlay ``out = scene * keep / 255 + ink`` (BGR ink,
    premultiplied) on an I420 frame: [(keep, add) for Y, U, V], uint8, U and V at
    ``half_size`` (the mean of each 2x2 block).

    On a plane P with offset o the blend is ``out_P = P * keep / 255 + (o + linear_P(ink))
    - keep * o / 255``. Luma in one uint8 transform of the ink, chroma only at half size
    (~10x cheaper than converting the whole panel in float; within a grey level of it).
    """
    luma = cv2.extractChannel(cv2.transform(ink, _INK_TO_YUV), 0)            # o + linear, rounded
    add_y = cv2.subtract(luma, cv2.LUT(keep, _offset_lut(YUV_OFFSET[0])))
    half_ink = cv2.resize(ink, half_size, interpolation=cv2.INTER_LINEAR).astype(np.float32)
    chroma = cv2.transform(half_ink, _INK_TO_YUV)
    half_keep = cv2.resize(keep, half_size, interpolation=cv2.INTER_LINEAR)
    k = half_keep.astype(np.float32)
    out = [(keep, add_y)]
    for c in range(2):
        add = cv2.scaleAdd(k, -YUV_OFFSET[1 + c] / 255.0, cv2.extractChannel(chroma, 1 + c))
        out.append((half_keep, cv2.convertScaleAbs(cv2.max(add, 0.0))))
    return out


__all__ = ["blend_planes"]
