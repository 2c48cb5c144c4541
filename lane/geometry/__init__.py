"""Stage 1, the road geometry: camera calibration (``calibration``), the bird's-eye
transform and its warps (``road``), and the vanishing point, hood and lane width
estimated from frames (``horizon``)."""
