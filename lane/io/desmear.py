"""A frame's motion blur taken out along its direction (``geometry.smear`` measures it).

A uniform streak of length ``L`` along the image direction ``theta`` (a camera moving or
shaking during the exposure) multiplies the spectrum along that direction by sinc(L f). Its
regularised (Wiener) inverse ``H / (H^2 + reg)`` is a 1-D kernel (``_inverse_taps``), drawn
along ``theta`` into a 2-D one (``desmear_kernel``). ``reg`` bounds the gain (at most
``1 / (2 sqrt(reg))``) at and near the sinc's zeros, where the streak left nothing to bring
back, so noise is not blown up there. Only the streak is inverted: the blur every direction
sees (defocus) is not.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from .frames import BgrFrame, Frame
from .yuv import I420Frame

_SUPPORT_LENGTHS = 2.0    # the kernel's half length, in streak lengths (the inverse echoes every L)
_DFT_POINTS = 4096        # the inverse's frequency grid (a kernel of a few dozen taps)


@functools.lru_cache(maxsize=32)
def _inverse_taps(length_px: float, reg: float) -> np.ndarray:
    """The taps of the regularised inverse of a 1-D box of ``length_px``, summing to 1,
    their tails tapered by a Hann window."""
    r = max(1, math.ceil(_SUPPORT_LENGTHS * length_px))
    f = np.fft.fftfreq(_DFT_POINTS)
    h = np.sinc(length_px * f)
    taps = np.fft.fftshift(np.real(np.fft.ifft(h / (h * h + reg))))
    c = _DFT_POINTS // 2
    taps = taps[c - r:c + r + 1] * np.hanning(2 * r + 3)[1:-1]
    return taps / taps.sum()


def desmear_kernel(length_px: float, angle_rad: float, *, reg: float) -> np.ndarray:
    """The kernel (float32, sums to 1) that inverts a streak of ``length_px`` (frame px) along
    the image direction ``angle_rad`` (0 along the rows, pi / 2 down the columns; x right,
    y down), regularised by ``reg``: one row or column along the axes, else the 1-D taps
    drawn along the direction, each split bilinearly between the four px around it."""
    taps = _inverse_taps(round(float(length_px), 2), float(reg))
    r = len(taps) // 2
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    if abs(s) < 1e-3 or abs(c) < 1e-3:
        row = taps.astype(np.float32)[None, :]
        return row if abs(s) < 1e-3 else np.ascontiguousarray(row.T)
    n = 2 * r + 3
    kernel = np.zeros((n, n), np.float64)
    for t, wgt in zip(range(-r, r + 1), taps):
        x, y = r + 1 + t * c, r + 1 + t * s
        x0, y0 = math.floor(x), math.floor(y)
        fx, fy = x - x0, y - y0
        kernel[y0, x0] += wgt * (1 - fx) * (1 - fy)
        kernel[y0, x0 + 1] += wgt * fx * (1 - fy)
        kernel[y0 + 1, x0] += wgt * (1 - fx) * fy
        kernel[y0 + 1, x0 + 1] += wgt * fx * fy
    return (kernel / kernel.sum()).astype(np.float32)


def desmeared(frame: Frame, length_px: float, angle_rad: float, *, reg: float) -> Frame:
    """A new frame of ``frame``'s kind with a streak of ``length_px`` along ``angle_rad``
    taken out (``desmear_kernel``; the frame itself when ``length_px`` is 0). An I420
    frame is filtered plane by plane, its half-size chroma with half the length."""
    if length_px <= 0:
        return frame
    if isinstance(frame, I420Frame):
        out = I420Frame(np.empty_like(frame.data))
        for src, dst, length in ((frame.y, out.y, length_px), (frame.u, out.u, 0.5 * length_px),
                                 (frame.v, out.v, 0.5 * length_px)):
            dst[...] = cv2.filter2D(src, -1, desmear_kernel(length, angle_rad, reg=reg), borderType=cv2.BORDER_REPLICATE)
        return out
    return BgrFrame(cv2.filter2D(frame.data, -1, desmear_kernel(length_px, angle_rad, reg=reg),
                                 borderType=cv2.BORDER_REPLICATE))


__all__ = ["desmear_kernel", "desmeared"]
