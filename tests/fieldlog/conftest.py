"""Fixtures of the fieldlog tests: small synthetic carrier/child log pairs with known truth."""

from __future__ import annotations

from pathlib import Path

import pytest

from ._common import SMALL, TINY, TRANSLATING, make_pair


@pytest.fixture(scope="session")
def small_pair(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return make_pair(tmp_path_factory.mktemp("fieldlog"), SMALL, "small")


@pytest.fixture(scope="session")
def translating_pair(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return make_pair(tmp_path_factory.mktemp("fieldlog"), TRANSLATING, "translating")


@pytest.fixture(scope="session")
def tiny_pair(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return make_pair(tmp_path_factory.mktemp("fieldlog"), TINY, "tiny")
