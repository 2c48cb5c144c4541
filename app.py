"""The lane web app: ``python app.py`` serves the pages and the API and runs the workers.

``create_app(test_config=None)`` is the Flask application factory. Settings come from
``web/settings.py`` (defaults -> ``<data dir>/config.json`` -> ``LANE_*`` environment ->
``test_config`` / command-line flags); ``python app.py --help`` lists the flags.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from typing import Any

from flask import Flask

from web import api, internal, pages
from web.errors import register_error_handlers
from web.services import init_services
from web.settings import BY_NAME, load_settings
from web.uploads import UploadGate, UploadRequest

# Room for the multipart envelope around a file of exactly the size limit.
MULTIPART_SLACK_BYTES = 64 * 1024


def create_app(test_config: Mapping[str, Any] | None = None) -> Flask:
    """Build the app; ``test_config`` overrides every other source of settings.

    Keys of ``test_config`` that are not lane settings (``TESTING``, ...) go to Flask as is.
    """
    test_config = dict(test_config or {})
    flask_only = {k: v for k, v in test_config.items() if k.upper() not in BY_NAME}
    settings = load_settings({k: v for k, v in test_config.items() if k.upper() in BY_NAME})

    app = Flask(__name__, instance_path=settings["DATA_DIR"])
    app.request_class = UploadRequest
    app.config.update(settings)
    # Werkzeug answers 413 as soon as Content-Length exceeds this (or the stream does)
    app.config["MAX_CONTENT_LENGTH"] = settings["MAX_UPLOAD_BYTES"] + MULTIPART_SLACK_BYTES
    app.json.sort_keys = False  # keep fields in the documented order
    app.config.update(flask_only)

    init_services(app)
    app.extensions["lane.uploads"] = UploadGate(settings)
    app.register_blueprint(pages.bp)
    app.register_blueprint(api.bp)
    app.register_blueprint(internal.bp)
    register_error_handlers(app)
    return app


def main(argv: list[str] | None = None) -> int:
    from web.runner import main as run

    return run(argv, create_app)


if __name__ == "__main__":
    sys.exit(main())
