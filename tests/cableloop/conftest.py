"""Fixtures of the package-level tests."""

from __future__ import annotations

import pytest

from tests.support import coldbuild


@pytest.fixture(scope="session")
def cold_build(tmp_path_factory: pytest.TempPathFactory) -> coldbuild.ColdBuild:
    """The package copied and warmed from a cold cache of its own, once per worker
    (tests/support/coldbuild.py); its users are in the xdist group ``cold_build``."""
    return coldbuild.build(tmp_path_factory.mktemp("cold_build"))
