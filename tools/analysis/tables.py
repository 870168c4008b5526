"""Text tables and progress through rich: aligned columns that never run together, plain
text (no escape codes, nothing wrapped) when the output is not a terminal."""
from __future__ import annotations

import io
import shutil
import sys

from rich import box
from rich.console import Console
from rich.measure import Measurement
from rich.table import Table

#: Width of a plain (not a terminal) rendering: wide enough that no table wraps.
PLAIN_WIDTH = 10_000
#: The header rule of a plain table, in ASCII: one line of dashes under the column names.
ASCII_HEAD = box.Box("    \n    \n -- \n    \n    \n    \n    \n    \n", ascii=True)


def is_terminal(stream=None) -> bool:
    """True if the stream (stdout by default) is an interactive terminal."""
    stream = sys.stdout if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # a closed or replaced stream
        return False


def table(columns, rows, *, right=None, title: str | None = None) -> Table:
    """A rich Table: `columns` the header names (None: no header), `rows` tuples of text;
    `right` the indices of right-aligned (numeric) columns (default: all but the first)."""
    n = len(columns) if columns else max((len(r) for r in rows), default=0)
    right = set(range(1, n)) if right is None else set(right)
    t = Table(box=ASCII_HEAD if columns else None, show_header=bool(columns), show_edge=False,
              pad_edge=False, padding=(0, 1), title=title, title_justify="left",
              header_style="bold", highlight=False)
    for i in range(n):
        t.add_column(columns[i] if columns else "", justify="right" if i in right else "left",
                     no_wrap=True)
    for r in rows:
        t.add_row(*("" if c is None else str(c) for c in r))
    return t


def console(stream=None) -> Console:
    """A console for the stream: the terminal's width and styles on a terminal, else plain."""
    stream = sys.stdout if stream is None else stream
    tty = is_terminal(stream)
    width = shutil.get_terminal_size().columns if tty else PLAIN_WIDTH
    return Console(file=io.StringIO(), force_terminal=tty, no_color=not tty,
                   color_system="standard" if tty else None, width=width, highlight=False,
                   markup=False, emoji=False, soft_wrap=not tty)


def render(*items, stream=None) -> str:
    """The text of rich renderables (or strings) as they print on `stream` (stdout by
    default): plain, without trailing spaces, unless the stream is a terminal. A table wider
    than the terminal is not squeezed (no cell is cut short): the terminal wraps its lines."""
    c = console(stream)
    if c.is_terminal:
        wide = c.options.update(max_width=PLAIN_WIDTH)
        need = max((Measurement.get(c, wide, item).maximum for item in items
                    if not isinstance(item, str)), default=0)
        c.width = max(c.width, need)
    for item in items:
        c.print(item)
    return "\n".join(line.rstrip() for line in c.file.getvalue().rstrip("\n").split("\n"))
