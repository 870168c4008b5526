"""The generated tables in docs/ built on the R13-H reports and the fault campaign are what the code gives now
(tools/studies/docs_tables.py; a file of their own so the test workers share the slow tables)."""
from __future__ import annotations

import pytest

from tests.test_docs_tables import SLOW_GROUPS, check_table, committed_blocks
from tools.studies import docs_tables


@pytest.fixture(scope="module")
def runs() -> docs_tables.Runs:
    return docs_tables.Runs()


@pytest.fixture(scope="module")
def committed() -> dict:
    return committed_blocks()


@pytest.mark.parametrize("name", SLOW_GROUPS["studies"])
def test_committed_table_is_what_the_code_gives_now(name, runs, committed):
    check_table(name, runs, committed)
