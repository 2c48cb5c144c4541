"""Left-right symmetry of a vehicle candidate's rear face, and the body's sides (pure).

A car's rear seen from behind is mirror-symmetric about a vertical axis: its side edges,
lamps, window and bumper. On the horizontal gradient a mirror flips the sign, so about the
true axis ``gx(a - k) = -gx(a + k)``; the normalised correlation of the gradient left of
an axis with the mirrored right side is ~1 on a car and ~0 on a tree's shadow, a barrier
edge or a bridge's shadow. The axis with the best correlation is the body's centre, and the
strongest pair of vertical edges placed symmetrically about it are its sides: the dark run
at the contact row can be wider (the car's cast shadow on the road beside it), the body is
not.

Cost: the face region above the contact band is resized to at most ``_COLS`` x ``_ROWS``
px first; then ~15 axes are tried on that.
"""

from __future__ import annotations

import cv2
import numpy as np

_COLS = 48       # the face region is resized to at most this many columns...
_ROWS = 16       # ...and rows before the gradients (a car's symmetry is coarse)
_MAX_HALF = 1.15    # the body's half width is at most this share of the run's (which holds its shadow)
_MARGIN = 0.4       # the face region reaches this share of the run's width beyond each end
_AXIS_SHIFT = 0.6   # the axis is searched this fraction of the box's half width either side of its centre


def _face(plane: np.ndarray, x0: float, x1: float, y0: float, y1: float):
    """The region (float32, resized) and its column scale (image px per region column)."""
    h, w = plane.shape[:2]
    margin = _MARGIN * (x1 - x0)
    c0, c1 = int(max(0, np.floor(x0 - margin))), int(min(w, np.ceil(x1 + margin)))
    r0, r1 = int(max(0, np.floor(y0))), int(min(h, np.ceil(y1)))
    if c1 - c0 < 8 or r1 - r0 < 3:
        return None, 1.0, c0
    patch = plane[r0:r1, c0:c1]
    cols, rows = min(_COLS, c1 - c0), min(_ROWS, r1 - r0)
    small = cv2.resize(patch, (cols, rows), interpolation=cv2.INTER_AREA).astype(np.float32)
    return small, (c1 - c0) / cols, c0


def _mirror_scores(gx: np.ndarray, face: np.ndarray, axes: np.ndarray, half: int) -> np.ndarray:
    """Per axis: the mean of two mirror correlations over ``half`` columns either side.

    - the horizontal gradient left of the axis against the negated mirror of its right;
    - the face itself, each row about its own mean (the road's fall-off from row to row is
      mirror-symmetric about any axis), left against right: a dark trunk at one end and a
      bright post at the other have mirrored edges, not a mirrored face.
    """
    k = np.arange(1, half + 1)
    li, ri = axes[:, None] - k[None, :], axes[:, None] + k[None, :]       # (A, half)
    out = np.zeros(len(axes))
    for plane, sign in ((gx, -1.0), (face, 1.0)):
        left, right = plane[:, li], plane[:, ri]                          # (rows, A, half)
        if sign > 0:
            row = 0.5 * (left.mean(axis=2, keepdims=True) + right.mean(axis=2, keepdims=True))
            left, right = left - row, right - row
        num = sign * (left * right).sum(axis=(0, 2))
        den = np.sqrt((left * left).sum(axis=(0, 2)) * (right * right).sum(axis=(0, 2)))
        out += 0.5 * np.where(den > 1e-6, num / np.maximum(den, 1e-6), 0.0)
    return out


def body_symmetry(plane: np.ndarray, box: tuple[float, float, float, float], min_width_px: float):
    """Symmetry score of the face above a contact candidate and the body's sides.

    Parameters
    ----------
    plane : (H, W) uint8 gray or luma
    box : (x0, y0, x1, y1) image px: the dark run's ends, the face's top and bottom rows
    min_width_px : float
        the narrowest car at this distance, px (the sides are not put closer)

    Returns
    -------
    score : float
        -1..1, the mirror correlation (gradient and face, see ``_mirror_scores``) about the best axis
    sides : (float, float)
        image x of the body's left and right sides (symmetric about the axis)
    """
    x0, y0, x1, y1 = box
    face, scale, c0 = _face(plane, x0, x1, y0, y1)
    if face is None:
        return 0.0, (x0, x1)
    gx = np.zeros_like(face)
    gx[:, 1:-1] = face[:, 2:] - face[:, :-2]
    gx = cv2.GaussianBlur(gx, (5, 1), 0)     # a column of tolerance: real cars are not mirror-exact
    ncol = face.shape[1]
    centre = ((x0 + x1) / 2 - c0) / scale - 0.5
    half_box = (x1 - x0) / 2 / scale
    shift = max(1, int(round(_AXIS_SHIFT * half_box)))
    c = int(round(centre))
    axes = np.arange(max(3, c - shift), min(ncol - 4, c + shift) + 1)
    if len(axes) == 0:
        return 0.0, (x0, x1)
    half = int(min(axes[0], ncol - 1 - axes[-1], int(round(half_box)) + 1))
    if half < 3:
        return 0.0, (x0, x1)
    scores = _mirror_scores(gx, face, axes, half)
    best = int(np.argmax(scores))
    score, a = float(scores[best]), int(axes[best])
    energy = np.abs(gx).sum(axis=0)
    energy = np.convolve(energy, [0.25, 0.5, 0.25], mode="same")
    lo = max(1, int(np.ceil(0.5 * min_width_px / scale)))
    hi = min(a - 1, ncol - 2 - a, int(_MAX_HALF * half_box))   # not the region's own ends
    if hi < lo:
        return score, (x0, x1)
    halves = np.arange(lo, hi + 1)
    both = np.minimum(energy[a - halves], energy[a + halves])
    hw = float(halves[int(np.argmax(both))])    # the strongest pair of edges mirrored about the axis
    ax = c0 + (a + 0.5) * scale
    return score, (ax - (hw + 0.5) * scale, ax + (hw + 0.5) * scale)


__all__ = ["body_symmetry"]
