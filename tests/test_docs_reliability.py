"""docs/RELIABILITY.md's frame table ("Frames: who reads what") against dbc/abs.dbc: every
message once, with the DBC's identifier, sender and receivers, and "E2E + SecOC" exactly
where the DBC gives a Data ID and the SecOC fields; no protection only where no node reads."""
from __future__ import annotations

from pathlib import Path

import pytest

from dbc.codec import data_id, load, secured

DOC = Path(__file__).resolve().parents[1] / "docs" / "RELIABILITY.md"
MARK = "<!-- frames table: checked by tests/test_docs_reliability.py -->"


def frame_table(text: str) -> dict[str, dict[str, str]]:
    """The rows of the table after MARK, by frame name (cells stripped)."""
    lines = text[text.index(MARK) + len(MARK):].strip().splitlines()
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    rows = {}
    for line in lines[2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.replace("\\|", "/").strip("|").split("|")]
        assert len(cells) == len(header), line
        row = dict(zip(header, cells))
        assert row["frame"] not in rows, f"{row['frame']} twice"
        rows[row["frame"]] = row
    return rows


ROWS = frame_table(DOC.read_text())
DB = load()


def test_the_table_lists_every_message_of_the_dbc_once():
    assert set(ROWS) == {m.name for m in DB.messages}


@pytest.mark.parametrize("m", DB.messages, ids=[m.name for m in DB.messages])
def test_each_row_is_the_dbc_s(m):
    row = ROWS[m.name]
    assert int(row["id"], 16) == m.frame_id
    assert row["sender"] == ", ".join(m.senders)
    readers = {r.strip() for r in row["read by"].split(",")} - {"-"}
    assert readers == set(m.receivers)
    assert row["what for"]
    if data_id(m) and secured(m):
        assert row["protection"] == "E2E + SecOC"
    else:
        assert not data_id(m) and not secured(m)
        assert row["protection"].startswith("none") and not m.receivers


def test_the_table_reader_fails_on_a_wrong_row():
    """The checks bite: a sender changed in the text is caught."""
    text = DOC.read_text().replace("| ECU_DIAG | 0x300 | ECU |", "| ECU_DIAG | 0x300 | PLANT |")
    assert frame_table(text)["ECU_DIAG"]["sender"] == "PLANT" != ", ".join(
        DB.get_message_by_name("ECU_DIAG").senders)
