"""Fixtures of the web tests; a test module loads them with
``pytest_plugins = ("tests.webfixtures",)`` (never import this module directly).
"""

from __future__ import annotations

import secrets

import pytest

from tests.webhelpers import TOKEN, Api, Clips, make_app, make_clips, postgres_database, redis_url_or_skip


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


@pytest.fixture
def services():
    """A Redis queue name and a PostgreSQL database of this test's own, both removed after."""
    redis_url = redis_url_or_skip()
    import redis

    name = f"lane-test-{secrets.token_hex(4)}"
    with postgres_database() as db_url:
        yield {"QUEUE": redis_url, "QUEUE_NAME": name, "DATABASE_URL": db_url, "WORKER_TOKEN": TOKEN}
    client = redis.Redis.from_url(redis_url)
    for key in client.scan_iter(match=f"*{name}*"):
        client.delete(key)
