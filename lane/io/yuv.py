"""Video frames in the decoder's own I420 (yuv420p) layout, and the colour maths with BGR.

ffmpeg decodes to I420 and x264 encodes I420. Converting every frame to BGR for the
pipeline and back for the encoder cost ~0.35 ms each way at 720p on one core (~0.7 ms
under the encoder's load), about a fifth of the lane work itself. The pipeline only reads
a small bird's-eye view and gray rows, and the HUD can draw plane by plane, so a video
frame stays I420 from the decoder to the encoder (``I420Frame``). Stills and the API
keep BGR arrays.

Colours follow OpenCV's own I420 conversions (BT.601, limited range), the ones the BGR
path used, so thresholds mean the same on both paths: gray = 255/219 (Y - 16) and the
yellowness (R + G) / 2 - B is a fixed mix of U and V.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

# BT.601 limited range, as cv2.COLOR_BGR2YUV_I420: rows Y, U, V of R, G, B, plus offsets.
_RGB_TO_YUV = np.array([[0.257, 0.504, 0.098],
                        [-0.148, -0.291, 0.439],
                        [0.439, -0.368, -0.071]])
YUV_OFFSET = (16.0, 128.0, 128.0)
_LUMA_GAIN = 255.0 / 219.0
# (R + G) / 2 - B = 0.3915 (V - 128) - 2.2135 (U - 128), from the inverse of the matrix above
_YEL_V, _YEL_U = 0.3915, -2.2135
_YEL_BIAS = -128.0 * (_YEL_V + _YEL_U)
# gray minus each of R, G, B (gray is 0.299 R + 0.587 G + 0.114 B = 255/219 (Y - 16)):
# R = gray + 1.596 (V - 128), G = gray - 0.391 (U - 128) - 0.813 (V - 128), B = gray + 2.018 (U - 128)
_DROP_R_V = -1.596
_DROP_G_U, _DROP_G_V = 0.391, 0.813
_DROP_B_U = -2.018
_GRAY_LUT = np.clip(np.round((np.arange(256) - 16.0) * _LUMA_GAIN), 0, 255).astype(np.uint8)


class I420Frame:
    """One I420 frame: a (H * 3/2, W) uint8 buffer holding the Y, U and V planes.

    ``y`` is (H, W); ``u`` and ``v`` are (H/2, W/2) views into the same buffer, so drawing
    on them draws on the frame. Sizes must be even (what yuv420p can hold whole).

    Raises
    ------
    ValueError
        ``data`` is not a 2-D uint8 array of an even I420 shape.
    """

    __slots__ = ("data", "width", "height", "y", "u", "v")

    def __init__(self, data: np.ndarray):
        if not (isinstance(data, np.ndarray) and data.dtype == np.uint8 and data.ndim == 2):
            raise ValueError("an I420 frame is a 2-D uint8 array of shape (H * 3/2, W)")
        rows, w = data.shape
        h = rows * 2 // 3
        if h * 3 != rows * 2 or h % 2 or w % 2 or h == 0 or w == 0 or not data.flags.c_contiguous:
            raise ValueError(f"{data.shape} is not a contiguous I420 layout of an even frame size")
        self.data = data
        self.width, self.height = w, h
        flat = data.reshape(-1)
        quarter = h * w // 4
        self.y = data[:h]
        self.u = flat[h * w:h * w + quarter].reshape(h // 2, w // 2)
        self.v = flat[h * w + quarter:].reshape(h // 2, w // 2)

    @classmethod
    def from_bgr(cls, bgr: np.ndarray) -> I420Frame:
        """Convert an even-sized (H, W, 3) uint8 BGR image."""
        return cls(cv2.cvtColor(np.ascontiguousarray(bgr), cv2.COLOR_BGR2YUV_I420))

    chroma_shift = 1   # U and V are at half size: full-size coordinates >> 1

    @property
    def size(self) -> tuple[int, int]:
        """(width, height), px."""
        return self.width, self.height

    @property
    def planes(self) -> tuple[tuple[np.ndarray, int, int | None], ...]:
        """What to draw on: (plane, shift, channel) for Y, U and V (colours converted per plane)."""
        return (self.y, 0, 0), (self.u, 1, 1), (self.v, 1, 2)

    def to_bgr(self) -> np.ndarray:
        """A new (H, W, 3) BGR copy (a full conversion: for rare uses, not per frame)."""
        return cv2.cvtColor(self.data, cv2.COLOR_YUV2BGR_I420)

    def with_bgr(self, bgr: np.ndarray) -> I420Frame:
        """A frame of this kind holding the (even-sized) BGR image ``bgr``."""
        return I420Frame.from_bgr(bgr)

    def gray(self, top: int = 0) -> np.ndarray:
        """Gray rows ``top:`` (what BGR2GRAY gives), straight from the Y plane."""
        return gray_from_luma(self.y[top:])

    def bev_features(self, warp, warp_chroma) -> tuple[np.ndarray, np.ndarray, Callable[[], np.ndarray],
                                                        Callable[[], np.ndarray]]:
        """The bird's-eye (lightness, yellowness, darkest channel, unsmoothed gray) under
        ``warp`` (full-size planes) and ``warp_chroma`` (half-size planes, made row by row:
        ``warp_chroma(make, shape)``, ``make(rows)`` the rows of a chroma-size plane, as
        ``geometry.road.warp_chroma_rows_to_bev``): ``yuv_features`` of the warped planes, and
        functions that make ``yuv_darkest`` of them and their gray before the smoothing (only
        over-exposed views ask)."""
        # yellowness at chroma size first: one plane to warp instead of two, on the rows the view sees
        u, v = self.u, self.v
        y = warp(self.y)
        gray = gray_from_luma(y)     # the unsmoothed gray: the lightness before its smoothing, and the raw gray
        light, yel = _smoothed_features(gray, warp_chroma(lambda rows: yellowness(u[rows], v[rows]), u.shape))
        return light, yel, lambda: yuv_darkest(y, warp_chroma(lambda rows: darkest_drop(u[rows], v[rows]),
                                                              u.shape)), lambda: gray


def gray_from_luma(y: np.ndarray) -> np.ndarray:
    """Full-range gray (what BGR2GRAY gives for the converted colours) from limited-range Y."""
    return cv2.LUT(y, _GRAY_LUT)


def yellowness(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(R + G) / 2 - B saturated to uint8, from U and V planes of the same size."""
    return cv2.addWeighted(v, _YEL_V, u, _YEL_U, _YEL_BIAS)


def colour_features(image_bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return (lightness, yellowness) of a BGR image, each (H, W) uint8.

    A 3-px horizontal smoothing first: single-pixel JPEG noise is not an edge. Yellowness
    is (R + G) / 2 - B: ~0 on grey asphalt, concrete and white paint, high on yellow
    paint; cheaper than LAB b and without OpenCV's first-call LAB table set-up.
    """
    img = cv2.blur(image_bgr, (3, 1))
    light = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    b, g, r = cv2.split(img)
    yel = cv2.subtract(cv2.addWeighted(r, 0.5, g, 0.5, 0.0), b)   # saturates at 0
    return light, yel


def darkest_channel(image_bgr: np.ndarray) -> np.ndarray:
    """Return min(B, G, R) of a BGR image, (H, W) uint8, with ``colour_features``' 3-px smoothing.

    The channel with the most headroom below saturation at each pixel: white paint is
    neutral and clips in all three channels, while a road lit or tinted off-white keeps
    a darker channel below 255 when the gray has clipped (over-exposure, low sun).
    """
    b, g, r = cv2.split(image_bgr)
    return cv2.blur(cv2.min(cv2.min(b, g), r), (3, 1))


def darkest_drop(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """How far the darkest of R, G, B lies below the gray, from U and V planes of one size:
    the largest of (gray - R, gray - G, gray - B), each a fixed mix of U and V (BT.601).
    Made at chroma size and warped once (nearest: it commutes with this per-pixel step)."""
    drop_r = cv2.addWeighted(v, _DROP_R_V, v, 0.0, -128.0 * _DROP_R_V)
    drop_g = cv2.addWeighted(u, _DROP_G_U, v, _DROP_G_V, -128.0 * (_DROP_G_U + _DROP_G_V))
    drop_b = cv2.addWeighted(u, _DROP_B_U, u, 0.0, -128.0 * _DROP_B_U)
    return cv2.max(drop_r, cv2.max(drop_g, drop_b))


def yuv_darkest(y: np.ndarray, drop: np.ndarray) -> np.ndarray:
    """``darkest_channel`` from a luma image and its ``darkest_drop`` of the same size."""
    return cv2.blur(cv2.subtract(gray_from_luma(y), drop), (3, 1))


def yuv_features(y: np.ndarray, yel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``colour_features`` from a luma image and a yellowness image of one size (an I420
    frame's warped Y plane and its ``yellowness``, warped)."""
    return _smoothed_features(gray_from_luma(y), yel)


def _smoothed_features(gray: np.ndarray, yel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lightness, yellowness) from a full-range gray and a yellowness image: ``colour_features``' 3-px smoothing."""
    return cv2.blur(gray, (3, 1)), cv2.blur(yel, (3, 1))


def yuv_colour(bgr) -> tuple[float, float, float]:
    """The (Y, U, V) values of a BGR colour."""
    b, g, r = (float(c) for c in bgr[:3])
    return tuple(float(np.clip(o + m @ (r, g, b), 0.0, 255.0)) for o, m in zip(YUV_OFFSET, _RGB_TO_YUV))


__all__ = ["I420Frame", "YUV_OFFSET", "colour_features", "darkest_channel", "darkest_drop", "gray_from_luma",
           "yellowness", "yuv_colour", "yuv_darkest", "yuv_features"]
