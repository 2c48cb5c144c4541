"""Stage 2, the marking pixels: the paint mask of the bird's-eye view (``threshold``),
the sparse dots-and-joints cues (``cues``), and the lane width measured on them (``width``)."""
