"""The edges: ffmpeg decoding and H.264 encoding (``video``), the decoder's I420 frames
(``yuv``), and the per-frame telemetry files (``telemetry``). Light to import: the web
process uses ``video.probe_video`` without loading the pipeline."""
