"""One frame interface for the pipeline and the HUD: ``BgrFrame`` beside ``I420Frame``.

A still (or any BGR array) becomes a ``BgrFrame``; a decoded video frame stays the
decoder's ``I420Frame``. Both answer the same small interface, so no stage asks which
kind it holds:

- ``size``: (width, height) px; ``data``: the buffer itself;
- ``gray(top)``: gray rows ``top:``; ``bev_features(warp, warp_chroma)``: the bird's-eye
  (lightness, yellowness) the marking mask is made of, and makers of its darkest channel
  and of its gray before the smoothing;
- ``planes``: (plane, shift, channel) to draw on, ``chroma_shift`` (0 or 1);
- ``to_bgr()``: a BGR array; ``with_bgr(bgr)``: a frame of the same kind holding ``bgr``.

``as_frame`` builds one at the pipeline's edge and is the one place a frame is checked
(``drawable``, for the HUD, wraps BGR arrays only: it draws in place).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import cv2
import numpy as np

from .yuv import I420Frame, colour_features, darkest_channel, gray_from_luma

_WANT = "an (H, W, 3) uint8 BGR array"


class BgrFrame:
    """An (H, W, 3) uint8 BGR image, wrapped without a copy (drawing on it draws on it).

    Raises
    ------
    ValueError
        ``data`` is not an (H, W, 3) uint8 array.
    """

    __slots__ = ("data", "width", "height")
    chroma_shift = 0   # one full-size plane

    def __init__(self, data: np.ndarray):
        if not (isinstance(data, np.ndarray) and data.dtype == np.uint8 and data.ndim == 3 and data.shape[2] == 3):
            raise ValueError(f"`frame` must be {_WANT} or an I420Frame")
        self.data = data
        self.height, self.width = data.shape[:2]

    @property
    def size(self) -> tuple[int, int]:
        """(width, height), px."""
        return self.width, self.height

    @property
    def planes(self) -> tuple[tuple[np.ndarray, int, int | None], ...]:
        """What to draw on: the one 3-channel plane (channel None: colours are BGR)."""
        return ((self.data, 0, None),)

    def to_bgr(self) -> np.ndarray:
        """The BGR array itself (no copy)."""
        return self.data

    def with_bgr(self, bgr: np.ndarray) -> BgrFrame:
        """A frame of this kind holding the BGR image ``bgr``."""
        return BgrFrame(bgr)

    def gray(self, top: int = 0) -> np.ndarray:
        """Gray rows ``top:``."""
        return cv2.cvtColor(self.data[top:], cv2.COLOR_BGR2GRAY)

    def bev_features(self, warp, warp_chroma) -> tuple[np.ndarray, np.ndarray, Callable[[], np.ndarray],
                                                        Callable[[], np.ndarray]]:
        """The bird's-eye (lightness, yellowness): ``colour_features`` of ``warp(data)``, and
        functions that make its ``darkest_channel`` and its gray before the smoothing (only
        over-exposed views ask) (``warp_chroma`` is for half-size planes; a BGR frame has none)."""
        bev = warp(self.data)
        return (*colour_features(bev), functools.partial(darkest_channel, bev),
                functools.partial(cv2.cvtColor, bev, cv2.COLOR_BGR2GRAY))


Frame = BgrFrame | I420Frame


def as_frame(frame: object) -> Frame:
    """Return ``frame`` as a ``BgrFrame`` or ``I420Frame``, or raise ValueError naming it.

    Frames are used as they are. Arrays: (H, W, 3) uint8 BGR is wrapped without a copy
    (when contiguous); gray (H, W) / (H, W, 1) and BGRA (H, W, 4) are converted.
    """
    if isinstance(frame, (BgrFrame, I420Frame)):
        return frame
    if not isinstance(frame, np.ndarray):
        raise ValueError(f"`frame` must be {_WANT}, got {type(frame).__name__}")  # noqa: TRY004 (the agreed contract: ValueError for every bad frame)
    if frame.dtype != np.uint8:
        raise ValueError(f"`frame` must be {_WANT}, got dtype {frame.dtype}")
    if frame.ndim not in (2, 3):
        raise ValueError(f"`frame` must be {_WANT}, got {frame.ndim} dimensions")
    if frame.size == 0:
        raise ValueError(f"`frame` must be a non-empty (H, W, 3) uint8 BGR array, got shape {frame.shape}")
    if frame.ndim == 2 or frame.shape[2] == 1:
        return BgrFrame(cv2.cvtColor(np.ascontiguousarray(frame.reshape(frame.shape[:2])), cv2.COLOR_GRAY2BGR))
    if frame.shape[2] == 4:
        return BgrFrame(cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_BGRA2BGR))
    if frame.shape[2] != 3:
        raise ValueError(f"`frame` must be {_WANT}, got {frame.shape[2]} channels")
    return BgrFrame(np.ascontiguousarray(frame))


def drawable(frame: object) -> Frame:
    """Return ``frame`` as a frame to draw on in place: frames as they are, an (H, W, 3)
    uint8 BGR array wrapped (never converted: the drawing must reach the caller's array).

    Raises
    ------
    ValueError
        Any other input.
    """
    return frame if isinstance(frame, (BgrFrame, I420Frame)) else BgrFrame(frame)


def smoothed(frame: Frame, sigma_px: float, share: float = 1.0) -> Frame:
    """A new frame of ``frame``'s kind, its BGR image Gaussian-smoothed by ``sigma_px`` and
    blended in by ``share`` (0: the frame itself)."""
    share = min(1.0, max(0.0, float(share)))
    if share <= 0.0 or sigma_px <= 0.0:
        return frame

    def smooth(bgr: np.ndarray) -> np.ndarray:
        out = cv2.GaussianBlur(bgr, (0, 0), sigma_px)
        return out if share >= 1.0 else cv2.addWeighted(out, share, bgr, 1.0 - share, 0.0)

    if isinstance(frame, I420Frame):
        # plane by plane, the chroma at its half size by half the width: a video frame stays
        # I420 (no conversion to BGR and back on every frame of a noisy video)
        out = np.empty_like(frame.data)
        smoothed_frame = I420Frame(out)
        for src, dst, sigma in ((frame.y, smoothed_frame.y, sigma_px), (frame.u, smoothed_frame.u, 0.5 * sigma_px),
                                (frame.v, smoothed_frame.v, 0.5 * sigma_px)):
            blurred = cv2.GaussianBlur(src, (0, 0), sigma)
            dst[...] = blurred if share >= 1.0 else cv2.addWeighted(blurred, share, src, 1.0 - share, 0.0)
        return smoothed_frame
    return BgrFrame(smooth(frame.data))


def coarse_gray(frame, step: int) -> np.ndarray:
    """The frame's lightness on a grid of every ``step``-th row and column, for frame
    statistics: a BGR frame's gray, an I420 frame's Y plane as it is (limited range: use
    ratios of levels counted from its own black on it)."""
    if isinstance(frame, I420Frame):
        return frame.y[::step, ::step]
    data = frame.data if isinstance(frame, BgrFrame) else frame
    return _bgr_grid_gray(data, step) if data.ndim == 3 else data[::step, ::step]


def _bgr_grid_gray(data: np.ndarray, step: int, row0: int = 0) -> np.ndarray:
    """The gray of a BGR array's grid of rows ``row0::step``, columns ``::step`` (contiguous).

    Whole rows first: OpenCV converts row-strided rows without a copy, where numpy's copy of a
    3-channel grid strided both ways is ~7x the conversion (a 1640x590 still: 4.1 vs 0.6 ms, and
    a still reads the grid once per candidate view); the gray is the same, pixel by pixel."""
    return np.ascontiguousarray(cv2.cvtColor(data[row0::step], cv2.COLOR_BGR2GRAY)[:, ::step])


def gray_grid(frame, step: int, row0: int = 0) -> np.ndarray:
    """The frame's gray (full range, what BGR2GRAY gives, for an I420 frame too) on the grid
    of rows ``row0::step`` and columns ``::step``: a statistic of neighbouring rows (pixel
    noise) from a few grids, without the whole frame's gray."""
    if isinstance(frame, I420Frame):
        return gray_from_luma(np.ascontiguousarray(frame.y[row0::step, ::step]))
    data = frame.data if isinstance(frame, BgrFrame) else frame
    return _bgr_grid_gray(data, step, row0) if data.ndim == 3 else np.ascontiguousarray(data[row0::step, ::step])


def gray_plane(frame) -> np.ndarray:
    """The whole frame's lightness as one (H, W) uint8 plane, cheaply: an I420 frame's Y
    plane as it is (limited range: use relative steps on it), a BGR frame converted to
    gray, a 2-D array as it is."""
    if isinstance(frame, I420Frame):
        return frame.y
    if isinstance(frame, BgrFrame):
        return frame.gray(0)
    return cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame


__all__ = ["BgrFrame", "Frame", "I420Frame", "as_frame", "coarse_gray", "drawable", "gray_plane"]
