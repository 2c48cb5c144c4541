"""Road geometry: the bird's-eye transform, found from the video itself.

STUB (issue 2): the dataclass below is the agreed interface; the estimation functions
are being written.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class RoadGeometry:
    """How one camera's image maps to a bird's-eye view of the road plane.

    Attributes
    ----------
    image_size : (int, int)
        (width, height) of the input frames, px.
    bev_size : (int, int)
        (width, height) of the bird's-eye image, px.
    bev_from_image, image_from_bev : ndarray (3, 3) float64
        Homographies mapping image px <-> bird's-eye px.
    m_per_px : float
        Metres per bird's-eye px (the view is built to be isotropic: the same scale
        across and along the road). A first estimate; the tracker refines it.
    camera_x_px : float
        Bird's-eye x of the camera's centre line at the bottom row (lateral position of
        the vehicle).
    vanishing_point : (float, float)
        Image px of the road's vanishing point.
    bottom_y : float
        Lowest image row of visible road (above any hood), px.
    source : str
        "auto" (estimated from frames), "config" (explicit override) or "default".
    """

    image_size: tuple[int, int]
    bev_size: tuple[int, int]
    bev_from_image: np.ndarray
    image_from_bev: np.ndarray
    m_per_px: float
    camera_x_px: float
    vanishing_point: tuple[float, float]
    bottom_y: float
    source: str = "default"
