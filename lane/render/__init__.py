"""Stage 6, drawing: the lane overlay and the HUD panel (``hud``)."""
