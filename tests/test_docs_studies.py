"""The generated tables in docs/ built on the R13-H reports and the fault campaign are what the code
gives now (tools/studies/docs_tables.py); a file of their own, so that the test workers
share the slow tables."""
from tests.test_docs_tables import slow_group

runs, committed, test_committed_table_is_what_the_code_gives_now = slow_group("studies")
