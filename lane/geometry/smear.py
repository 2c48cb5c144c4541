"""The direction and length of a frame's motion blur (camera shake, a long exposure).

Defocus blurs every edge alike; a smear blurs only the edges whose normal runs along it,
and a lane line by how far the smear moves it across its own direction. Per direction
``phi`` the blur an edge of normal ``phi`` sees (``directional_blurs_px``) of a smear of
sigma ``s`` along ``theta`` over a defocus ``d`` is ``d^2 + s^2 cos^2(phi - theta)``:
four directions (0, 45, 90, 135 degrees) fit ``a + b cos 2 phi + c sin 2 phi``, whose
phase is the smear's direction and amplitude its sigma (``frame_smear``).

A line of image direction ``psi`` moved by ``t`` along ``theta`` sits
``t sin(theta - psi) / sin(psi)`` further along the row, which is what the paint test,
sampling the road beside a line along the rows, sees (``row_smear_px``): a smear along the
rows spreads every line by its full length, one up and down spreads the ego lines (about
45 degrees) as much and a vertical line not at all.

A uniform streak of length L (the camera moving during the exposure) is also read as a box:
its spectrum along ``theta`` has zeros every 1 / L, a negative peak at L in the power cepstrum
of the region's profiles along ``theta`` (``box_length_px``), taken when the gradient measure
confirms it (``frame_box_smear``); ``io.desmear`` inverts it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

_PROBE_PX = 2.0          # the known extra blur (sigma, work px) each direction is measured against
_TOP_SHARE = 0.02        # the strongest 2 % of each direction's gradients: edges, not the road's texture
_WORK_WIDTH_PX = 640     # measured on a copy this wide (the units of the sharp references)
_DIRECTIONS = (0.0, 0.25 * math.pi, 0.5 * math.pi, 0.75 * math.pi)


@dataclass(frozen=True)
class Smear:
    """A frame's motion blur: ``sigma_px`` (frame px, a Gaussian sigma; a box of length L
    has L / sqrt(12)) along the image direction ``angle_rad`` (0 along the rows, pi / 2 down
    the columns; x right, y down), beyond the blur every direction sees (``defocus_px``).
    ``sigma_px`` 0: no smear."""

    angle_rad: float = 0.0
    sigma_px: float = 0.0
    defocus_px: float = 0.0


NO_SMEAR = Smear()


def _probe(src: np.ndarray, k: int) -> np.ndarray:
    """``src`` blurred by a Gaussian of ``_PROBE_PX`` along direction ``_DIRECTIONS[k]`` only:
    separable along the rows and columns, a weighted sum of diagonal shifts (px steps of
    sqrt 2) along the diagonals (a dense rotated kernel cost ~3 ms a direction at 640 px)."""
    if k % 2 == 0:
        ksize = (int(6 * _PROBE_PX) | 1, 1) if k == 0 else (1, int(6 * _PROBE_PX) | 1)
        return cv2.GaussianBlur(src, ksize, _PROBE_PX, sigmaY=_PROBE_PX)
    step = _PROBE_PX / math.sqrt(2.0)          # the sigma in diagonal steps
    r = int(math.ceil(3.0 * step))
    wgt = np.exp(-0.5 * (np.arange(-r, r + 1) / step) ** 2)
    wgt /= wgt.sum()
    h, w = src.shape
    pad = cv2.copyMakeBorder(src, r, r, r, r, cv2.BORDER_REPLICATE)
    sx = 1 if _DIRECTIONS[k] < 0.5 * math.pi else -1
    out = np.zeros_like(src)
    for i, t in enumerate(range(-r, r + 1)):
        out += np.float32(wgt[i]) * pad[r + t:r + t + h, r + sx * t:r + sx * t + w]
    return out


def directional_blurs_px(gray: np.ndarray) -> tuple[float, ...]:
    """The blur (Gaussian sigma, px) of a gray image's edges whose normal runs along each of
    ``_DIRECTIONS``: each direction's strongest gradients (``_TOP_SHARE``) are blurred again by
    ``_PROBE_PX`` along it (``_probe``), and the median ratio of the two gives sigma (as
    ``horizon.edge_blur_px`` does for the strongest edges of any direction)."""
    if gray.size < 64 or min(gray.shape[:2]) < 8:
        return (0.0,) * len(_DIRECTIONS)
    src = cv2.GaussianBlur(gray, (5, 5), 0).astype(np.float32)
    gx, gy = cv2.Sobel(src, cv2.CV_32F, 1, 0), cv2.Sobel(src, cv2.CV_32F, 0, 1)
    out = []
    for k, angle in enumerate(_DIRECTIONS):
        c, s = np.float32(math.cos(angle)), np.float32(math.sin(angle))
        first = np.abs(c * gx + s * gy)
        probe = _probe(src, k)
        again = np.abs(c * cv2.Sobel(probe, cv2.CV_32F, 1, 0) + s * cv2.Sobel(probe, cv2.CV_32F, 0, 1))
        flat = first[::2].ravel()
        q = int((1.0 - _TOP_SHARE) * (flat.size - 1))
        strong = first >= max(float(np.partition(flat, q)[q]), 1e-3)
        if not strong.any():
            out.append(0.0)
            continue
        ratio = min(float(np.median(again[strong] / first[strong])), 0.99)
        out.append(_PROBE_PX * ratio / math.sqrt(1.0 - ratio * ratio))
    return tuple(out)


def smear_from_blurs(blurs: tuple[float, float, float, float], *, sharp_anisotropy_px: float) -> Smear:
    """The ``Smear`` whose ``d^2 + s^2 cos^2(phi - theta)`` fits the blurs measured at 0, 45,
    90 and 135 degrees; ``s`` less ``sharp_anisotropy_px`` (quadrature: sharp footage's edges
    are not alike in every direction either) and 0 when no more."""
    v = np.square(np.asarray(blurs, np.float64))
    a = float(v.mean())
    b = 0.5 * float(v[0] - v[2])
    c = 0.5 * float(v[1] - v[3])
    amp = math.hypot(b, c)             # s^2 / 2
    theta = 0.5 * math.atan2(c, b) % math.pi
    s2 = 2.0 * amp - sharp_anisotropy_px ** 2
    defocus = math.sqrt(max(0.0, a - amp))
    return Smear(theta, math.sqrt(s2), defocus) if s2 > 0 else Smear(theta, 0.0, defocus)


def frame_smear(gray: np.ndarray, *, sharp_anisotropy_frac: float) -> Smear:
    """The ``Smear`` of a gray frame region (its px), measured on its ``_WORK_WIDTH_PX`` copy;
    ``sharp_anisotropy_frac``: the smear sharp footage reads (sigma / width)."""
    h, w = gray.shape[:2]
    scale = 1.0
    if w > _WORK_WIDTH_PX:
        scale = w / _WORK_WIDTH_PX
        gray = cv2.resize(gray, (_WORK_WIDTH_PX, max(8, round(h / scale))), interpolation=cv2.INTER_AREA)
    blurs = directional_blurs_px(gray)
    sm = smear_from_blurs(blurs, sharp_anisotropy_px=sharp_anisotropy_frac * min(w, _WORK_WIDTH_PX))
    return Smear(sm.angle_rad, sm.sigma_px * scale, sm.defocus_px * scale)


def _lines_along(gray: np.ndarray, angle_rad: float, *, max_len: int = 512, max_lines: int = 400) -> np.ndarray:
    """Gray profiles (lines x samples, float32) along the image direction ``angle_rad``, each
    wholly inside the region (no border filled in): as long as the region allows, up to
    ``max_len`` px, their starts on an even grid, at most ``max_lines``."""
    h, w = gray.shape[:2]
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    n = int(min(max_len, (w - 1) / max(abs(c), 1e-6), (h - 1) / max(abs(s), 1e-6)))
    if n < 16:
        return np.zeros((0, 0), np.float32)
    dx, dy = (n - 1) * c, (n - 1) * s          # a line's extent
    x_lo, x_hi = max(0.0, -dx), min(w - 1.0, w - 1.0 - dx)
    y_lo, y_hi = max(0.0, -dy), min(h - 1.0, h - 1.0 - dy)
    area = max((x_hi - x_lo + 1) * (y_hi - y_lo + 1), 1.0)
    step = max(1.0, math.sqrt(area / max_lines))
    xs, ys = np.meshgrid(np.arange(x_lo, x_hi + 1e-6, step), np.arange(y_lo, y_hi + 1e-6, step))
    t = np.arange(n, dtype=np.float64)
    map_x = (xs.reshape(-1, 1) + t * c).astype(np.float32)
    map_y = (ys.reshape(-1, 1) + t * s).astype(np.float32)
    return cv2.remap(gray.astype(np.float32), map_x, map_y, cv2.INTER_LINEAR)


def box_length_px(gray: np.ndarray, angle_rad: float, *, max_px: float, min_px: float = 3.0,
                  min_prominence: float = 0.0) -> float:
    """The length (px) of a box smear along the image direction ``angle_rad`` of a gray
    region, from its cepstrum, or 0 when none lies in ``min_px``..``max_px`` (a peak whose
    depth below the range's median is under ``min_prominence`` times the range's median
    absolute deviation is none).

    A streak of length L multiplies the spectrum along its direction by sinc(L f), whose zeros
    repeat every 1 / L: the mean log power spectrum of the region's lines along the smear
    (``_lines_along``, each windowed) has a ripple of that period, and its inverse transform a
    negative peak at L (the power cepstrum). The scene's own spectrum is smooth and adds no
    such peak; texture that repeats does (an upscaled frame's resampling grid, a few px), so
    the length is only a candidate the gradient measure must confirm (``frame_box_smear``)."""
    lines = _lines_along(gray, angle_rad)
    if lines.size == 0:
        return 0.0
    lines = lines - lines.mean(axis=1, keepdims=True)
    power = np.abs(np.fft.rfft(lines * np.hanning(lines.shape[1]).astype(np.float32)[None, :], axis=1)) ** 2
    log_power = np.log(power.mean(axis=0) + 1e-6)
    cepstrum = np.fft.irfft(log_power - log_power.mean())
    lo, hi = max(2, math.ceil(min_px)), min(int(max_px), len(cepstrum) // 2 - 1)
    if hi <= lo:
        return 0.0
    part = cepstrum[lo:hi + 1]
    k = int(np.argmin(part))
    mid = float(np.median(part))
    if mid - float(part[k]) < min_prominence * float(np.median(np.abs(part - mid))):
        return 0.0
    return float(lo + k)


def frame_box_smear(gray: np.ndarray, *, sharp_anisotropy_frac: float, max_frac: float,
                    agree: tuple[float, float], min_prominence: float) -> tuple[float, float]:
    """(length px, image direction rad) of a gray frame region's motion blur as a box (a
    uniform streak), or (0, 0): the direction from ``frame_smear``, the length from the
    cepstrum along it (``box_length_px``, up to ``max_frac`` of the width), taken only when
    its cepstral peak stands ``min_prominence`` deviations out and its sigma (L / sqrt 12)
    lies within ``agree`` times the gradient measure's. Both must see the smear: defocus gives the cepstrum no peak of its own (its pick, tens of px, is
    far from the small anisotropy the gradients read), an upscaled frame's resampling grid
    gives a peak the gradients do not confirm (they read no smear), and a sharp drawn road
    whose few edge directions read as a smear gives no clear peak (1.0-2.1 deviations; the
    shared frames' streaks 2-20, most 3.3 and more)."""
    sm = frame_smear(gray, sharp_anisotropy_frac=sharp_anisotropy_frac)
    if sm.sigma_px <= 0:
        return 0.0, 0.0
    length = box_length_px(gray, sm.angle_rad, max_px=max_frac * gray.shape[1], min_prominence=min_prominence)
    if length <= 0:
        return 0.0, 0.0
    ratio = length / math.sqrt(12.0) / sm.sigma_px
    return (length, sm.angle_rad) if agree[0] <= ratio <= agree[1] else (0.0, 0.0)


def row_smear_px(smear: Smear, line_angle_rad: float) -> float:
    """How far (sigma, frame px) ``smear`` spreads a line of image direction ``line_angle_rad``
    along the rows: ``s |sin(theta - psi) / sin(psi)|``; a near-horizontal line (whose row
    offset is unbounded) is capped at 4 ``s``."""
    if smear.sigma_px <= 0:
        return 0.0
    sin_psi = abs(math.sin(line_angle_rad))
    return smear.sigma_px * min(4.0, abs(math.sin(smear.angle_rad - line_angle_rad)) / max(sin_psi, 1e-6))


def lane_edge_blur_px(smear: Smear, line_angles_rad: tuple[float, ...] = (0.25 * math.pi, 0.75 * math.pi)) -> float:
    """The blur (sigma, px) ``smear`` leaves on the edges of lines of the image directions
    ``line_angles_rad`` (default: the ego lines' usual 45 degrees each way), the mean over them:
    a line's edge normal is across it, so the smear blurs it by ``s |sin(theta - psi)|`` over
    the defocus. The segment VP votes on such edges while the strongest edges of a frame shaken
    up and down are its sharp vertical ones (poles, the smeared lights' sides)."""
    if smear.sigma_px <= 0:
        return smear.defocus_px
    return float(np.mean([math.hypot(smear.defocus_px, smear.sigma_px * math.sin(smear.angle_rad - a))
                          for a in line_angles_rad]))


__all__ = ["box_length_px", "frame_box_smear", "lane_edge_blur_px", "NO_SMEAR", "Smear", "directional_blurs_px", "frame_smear", "row_smear_px", "smear_from_blurs"]
