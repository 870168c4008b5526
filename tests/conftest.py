"""Shared test data: the short scenario most system and CLI tests brake on."""
from __future__ import annotations

from pathlib import Path

import pytest

#: tests/data/short.toml: dry 0.5 s from 15 m/s, then wet.
SHORT_SCENARIO = str(Path(__file__).parent / "data" / "short.toml")


@pytest.fixture(scope="session")
def short_toml() -> str:
    """The path of the short scenario (a .toml file, as a user would give it)."""
    return SHORT_SCENARIO


#: The test files that take minutes (the generated tables' checks, the process tests), run
#: first: `--dist loadfile` hands files to the two workers in collection order, so the long
#: ones start at once and the short ones fill the gaps instead of one long file running
#: alone at the end.
SLOW_FIRST = ("test_docs_reproduction.py", "test_docs_realistic.py", "test_docs_oracle.py",
              "test_docs_studies.py", "test_docs_estimators.py", "test_system.py")


def pytest_collection_modifyitems(config, items):
    """Put the SLOW_FIRST files ahead of the rest, each file's tests in their own order."""
    rank = {name: i for i, name in enumerate(SLOW_FIRST)}
    items.sort(key=lambda item: rank.get(Path(str(item.fspath)).name, len(SLOW_FIRST)))
