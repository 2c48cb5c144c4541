"""The web app and its background workers (issue 4).

Dependencies point one way: ``app.py`` -> ``web`` (views, store, queue) -> ``lane``.
Views only check uploads (``lane.io.video.probe_video``, ``lane.config``) and read records;
all processing happens in ``web.tasks.run_job`` inside a worker process.
"""
