"""The edges: what a video file is (``probe``), decoding and H.264 encoding through
ffmpeg pipes (``video``), the two frame kinds (``frames``, ``yuv``: the decoder's I420
frames and their colour maths), and the per-frame telemetry files (``telemetry``).
Light to import: the web process uses ``probe.probe_video`` without loading the pipeline."""
