"""Stage 6, drawing: the lane overlay, the HUD panel and the inset (``hud``), and the
panel's words (``text``)."""
