"""Fixtures of the web tests; a test module loads them with
``pytest_plugins = ("tests.webfixtures",)`` (never import this module directly).
"""

from __future__ import annotations

import pytest

from tests.webhelpers import Api, Clips, make_app, make_clips


@pytest.fixture(scope="session")
def clips(tmp_path_factory) -> Clips:
    return make_clips(tmp_path_factory.mktemp("clips"))


@pytest.fixture
def app(tmp_path):
    return make_app(tmp_path / "data")


@pytest.fixture
def client(app):
    return app.test_client()


@pytest.fixture
def api(client) -> Api:
    return Api(client)
