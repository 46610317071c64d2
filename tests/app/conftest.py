"""Fixtures the app tests share, found by pytest instead of imported off sys.path.

``server``: the real app (``create_app``) on a SimLink behind a TestClient, logged in as
the experimenter (``apptest_support.serve``). ``pg_cluster`` / ``pg_url``: a throwaway
PostgreSQL server for the session and a fresh database per test (``pg_util``).
"""

from __future__ import annotations

import pytest

from tests.app.apptest_support import serve
from tests.app.pg_util import pg_cluster, pg_url  # noqa: F401 (fixtures, re-exported to pytest)


@pytest.fixture
def server(tmp_path):
    with serve(tmp_path) as srv:
        yield srv
