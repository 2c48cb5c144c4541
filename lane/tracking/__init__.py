"""Stage 4, tracking: the Kalman tracker and the metric values (``tracker``), and the
small votes it owns for direction, departure and line type (``votes``)."""
