"""The `abs-sim` entry point: a Ctrl-C at any moment, also while the modules load, is one line.

`tools.cli` imports numpy, matplotlib's helpers, cantools and the rest before its
main() can catch anything; this module imports nothing heavy, so the
KeyboardInterrupt of an early Ctrl-C lands in its try.
"""
from __future__ import annotations

import signal
import sys

#: a SIGINT arrived while the modules loaded (see _on_sigint)
_sigint_seen = False


def _on_sigint(signum, frame) -> None:
    """Python's own Ctrl-C handler (KeyboardInterrupt), remembering that it ran: C code
    such as numpy's import of datetime can swallow the KeyboardInterrupt and leave only
    an ImportError with no trace of it ("PyCapsule_Import could not import module")."""
    global _sigint_seen
    _sigint_seen = True
    raise KeyboardInterrupt


def _interrupted(exc: BaseException) -> bool:
    """The exception is, or was raised while handling, a KeyboardInterrupt: numpy, for one,
    turns a Ctrl-C inside its own import into an ImportError."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def main() -> int:
    """Load the command line and run it; 130 with one line on an interrupt while loading."""
    global _sigint_seen
    _sigint_seen = False
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _on_sigint)
    try:
        from tools.cli import main as cli_main  # here: a Ctrl-C while the CLI loads lands in the try

        return cli_main()
    except KeyboardInterrupt:
        print("abs-sim: interrupted", file=sys.stderr)
        return 130
    except ImportError as exc:
        if not (_sigint_seen or _interrupted(exc)):
            raise
        print("abs-sim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
