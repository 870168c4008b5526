"""`abs-sim docs`: regenerate (--write) or check (--check) the tables in docs/ and README.md
that the code produces (tools/studies/docs_tables.py)."""
from __future__ import annotations

import sys
from pathlib import Path

from tools.cli.common import UsageError
from tools.studies import docs_tables

#: The checkout this package runs from: README.md and docs/ are beside tools/.
ROOT = Path(__file__).resolve().parents[2]


def _do_docs(args) -> int:
    root = Path(args.root) if args.root else ROOT
    names = args.only or None
    for n in names or ():
        if n not in docs_tables.TABLES:
            raise UsageError(f"--only {n}: no such table (one of {', '.join(docs_tables.TABLES)})")
    if not (root / "README.md").is_file() or not (root / "docs").is_dir():
        raise UsageError(f"{root}: no README.md and docs/ here (a checkout is needed; --root DIR)")
    if args.fast:
        names = [n for n in names or docs_tables.TABLES if not docs_tables.TABLES[n].slow]
    if args.list:
        for t in docs_tables.TABLES.values():
            print(f"{t.name:<24} {t.path}{'  (slow)' if t.slow else ''}")
        return 0
    if args.write:
        try:
            changed = docs_tables.write(root, names)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        print("rewritten: " + ", ".join(changed) if changed else "every table was up to date")
        return 0
    stale = docs_tables.check(root, names) + docs_tables.unknown_blocks(root)
    for name in stale:
        t = docs_tables.TABLES.get(name)
        where = f"{t.path}: " if t else ""
        print(f"abs-sim docs: stale or missing table {where}{name} (abs-sim docs --write)",
              file=sys.stderr)
    return 1 if stale else 0


def add_subparser(subparsers) -> None:
    """The `docs` subcommand and its options."""
    p = subparsers.add_parser("docs", help="regenerate or check the generated tables of docs/ and README.md")
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--write", action="store_true", help="rewrite every generated table in place")
    mode.add_argument("--check", action="store_true",
                      help="exit 1 naming each table that differs from what the code gives now")
    mode.add_argument("--list", action="store_true", help="the tables and the files they live in")
    p.add_argument("--only", action="append", metavar="NAME", help="this table only (repeatable)")
    p.add_argument("--fast", action="store_true",
                   help="skip the slow tables (the ones that brake many cars; about 10 s instead of minutes)")
    p.add_argument("--root", metavar="DIR", default=None,
                   help="the checkout whose README.md and docs/ to use (default: this package's)")
    p.set_defaults(func=_do_docs)
