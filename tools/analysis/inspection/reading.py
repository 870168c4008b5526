"""Reading a CAN log for `abs-sim inspect`: every frame in file order, with its line.

The log is read with python-can's `can.LogReader` (.log candump, .asc, .blf;
.gz of those). Damage is reported as one line naming the place (`LOG:LINE:
...` for the text formats, the byte offset for BLF) through `LogError`: a
candump log must end with a complete line, a BLF file must be as long as its
header says. An ASC file without `End TriggerBlock` (can-utils' `log2asc`
writes none) is read as python-can reads it, with a warning: its last line
cannot tell a cut file from a complete one.
"""
from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import can
from can.io.blf import FILE_HEADER_SIZE

SUFFIXES = (".log", ".asc", ".blf")


class LogError(Exception):
    """The log cannot be read (missing, unknown format, damaged, truncated): one line."""


# --------------------------------------------------------------------------- reading


@dataclass(slots=True)
class Frame:
    """One logged frame; `line` is its line in a text log (None for BLF)."""

    timestamp: float
    arbitration_id: int
    extended: bool
    data: bytes
    channel: object
    line: int | None
    error: bool = False
    remote: bool = False


class _LineCounter:
    """Wraps a reader's text file: counts the lines python-can takes, keeps those it skips."""

    def __init__(self, f) -> None:
        self._f = f
        self.n = 0
        self.last = ""
        self.pending: list[tuple[int, str]] = []

    def __iter__(self):
        return self

    def __next__(self) -> str:
        line = next(self._f)
        self.n += 1
        self.last = line
        self.pending.append((self.n, line))
        return line

    def take(self) -> list[tuple[int, str]]:
        """The lines read since the previous frame, without the frame's own line."""
        skipped, self.pending = self.pending[:-1], []
        return skipped

    def __getattr__(self, name):
        return getattr(self._f, name)


_ASC_NON_FRAME = re.compile(
    r"^\s*$|^date\s|^base\s|^(no\s+)?internal\s+events\s+logged|^//|^begin\s+triggerblock"
    r"|^end\s+triggerblock|^\d+(\.\d+)?\s+start\s+of\s+measurement", re.IGNORECASE)


def _first_undecodable_line(path: Path, encoding: str) -> int:
    with open(path, "rb") as f:
        for n, raw in enumerate(f, 1):
            try:
                raw.decode(encoding)
            except UnicodeDecodeError:
                return n
    return 0


def _short(text: str, limit: int = 60) -> str:
    text = text.rstrip("\r\n")
    return repr(text if len(text) <= limit else text[:limit] + "...")


@dataclass
class LogData:
    """The frames of one log, its path and format, and the warnings of reading it."""

    path: str
    format: str
    frames: list
    warnings: list = field(default_factory=list)


def read_log(path) -> LogData:
    """All frames of a log, in file order; LogError on anything unreadable."""
    p = Path(path)
    name = str(path)
    if not p.exists():
        raise LogError(f"{name}: no such file")
    if not p.is_file():
        raise LogError(f"{name}: not a file")
    suffixes = [s.lower() for s in p.suffixes]
    fmt = suffixes[-2] if suffixes and suffixes[-1] == ".gz" and len(suffixes) > 1 else \
        (suffixes[-1] if suffixes else "")
    if fmt not in SUFFIXES:
        raise LogError(f"{name}: unknown log format {fmt or '(no suffix)'!r} "
                       f"(use {', '.join(SUFFIXES)})")
    try:
        reader = can.LogReader(name)
    except Exception as exc:  # noqa: BLE001 - python-can raises many kinds on a bad header
        raise LogError(f"{name}: not a readable {fmt} log: {_reason(exc)}") from None
    counter = None
    text = fmt in (".log", ".asc")
    if text and hasattr(reader, "file") and hasattr(reader.file, "readline"):
        counter = _LineCounter(reader.file)
        reader.file = counter
    frames: list[Frame] = []
    warnings: list[str] = []
    ignored = 0
    try:
        for msg in reader:
            line = None
            if counter is not None:
                line = counter.n
                for n, skipped in counter.take():
                    if fmt == ".asc" and not _ASC_NON_FRAME.match(skipped.strip()):
                        ignored += 1
                        if ignored <= 5:
                            warnings.append(f"{name}:{n}: line ignored (not a CAN frame): "
                                            f"{_short(skipped)}")
            frames.append(Frame(float(msg.timestamp), int(msg.arbitration_id),
                                bool(msg.is_extended_id), bytes(msg.data or b""), msg.channel,
                                line, bool(msg.is_error_frame), bool(msg.is_remote_frame)))
    except UnicodeDecodeError as exc:
        n = _first_undecodable_line(p, exc.encoding or "utf-8") or (counter.n + 1 if counter else 0)
        raise LogError(f"{name}:{n}: not text ({exc.encoding} cannot decode byte "
                       f"0x{exc.object[exc.start]:02x}); {len(frames)} frames before it") from None
    except Exception as exc:  # noqa: BLE001 - any parse error of python-can's readers
        if counter is not None:
            raise LogError(f"{name}:{counter.n}: cannot parse line {_short(counter.last)}: "
                           f"{_reason(exc)}; {len(frames)} frames before it") from None
        where = _tell(reader)
        raise LogError(f"{name}: damaged {fmt} file{where}: {_reason(exc)}; "
                       f"{len(frames)} frames before it") from None
    finally:
        try:
            reader.stop()
        except Exception:  # noqa: BLE001 - closing a damaged file must not mask the report
            pass
    if ignored > 5:
        warnings.append(f"{name}: {ignored} lines ignored in all (not CAN frames)")
    _check_complete(p, fmt, counter, frames, reader, warnings)
    if not frames:
        raise LogError(f"{name}: no CAN frames in the log")
    _check_timestamps(name, frames, warnings)
    return LogData(name, fmt, frames, warnings)


def _check_timestamps(name: str, frames: list, warnings: list) -> None:
    """Warn about timestamps that are not finite or go backwards: what is measured on the
    log's clock (periods, jitter, rates) is then not meaningful."""
    def where(fr) -> str:
        return f"{name}:{fr.line}" if fr.line is not None else name

    bad = [fr for fr in frames if not math.isfinite(fr.timestamp)]
    if bad:
        warnings.append(f"{where(bad[0])}: {len(bad)} frame(s) with a timestamp that is not finite "
                        f"({bad[0].timestamp}); periods and rates on the log's clock are not meaningful")
    back, first = 0, None
    last = None
    for fr in frames:
        if not math.isfinite(fr.timestamp):
            continue
        if last is not None and fr.timestamp < last.timestamp:
            back += 1
            first = first or (last, fr)
        last = fr
    if back:
        a, b = first
        warnings.append(f"{where(b)}: the timestamps go backwards {back} time(s), first "
                        f"{a.timestamp:.6f} -> {b.timestamp:.6f} s; periods and rates on the log's "
                        "clock are not meaningful")


def _reason(exc: Exception) -> str:
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _tell(reader) -> str:
    try:
        return f" at byte {reader.file.tell()}"
    except Exception:  # noqa: BLE001
        return ""


def _check_complete(p: Path, fmt: str, counter, frames, reader, warnings: list) -> None:
    """A candump log ends with a whole line, a BLF file has its header's size (LogError if
    not); an ASC log without End TriggerBlock is a warning."""
    name = str(p)
    if p.suffix.lower() == ".gz":
        return
    size = p.stat().st_size
    if fmt == ".log" and size:
        with open(p, "rb") as f:
            f.seek(-1, os.SEEK_END)
            if f.read(1) not in (b"\n", b"\r"):
                n = counter.n if counter is not None else "?"
                raise LogError(f"{name}:{n}: the last line is incomplete (no end of line): "
                               f"the log is truncated; {max(0, len(frames) - 1)} complete frames "
                               "before it")
    elif fmt == ".asc":
        last = counter.last.strip() if counter is not None else ""
        if not last.lower().startswith("end triggerblock"):
            n = counter.n if counter is not None else "?"
            if not frames:
                raise LogError(f"{name}:{n}: no CAN frames and no 'End TriggerBlock': not an ASC "
                               "log, or cut before its first frame")
            warnings.append(f"{name}:{n}: no 'End TriggerBlock' after the last line {_short(last)} "
                            f"(can-utils' log2asc writes none; else the log is truncated): "
                            f"{len(frames)} frames read")
    elif fmt == ".blf":
        expected = getattr(reader, "file_size", None)
        if expected and size < expected:
            raise LogError(f"{name}: truncated: the BLF header gives {expected} bytes, the file "
                           f"has {size}; {len(frames)} frames readable")
        if expected == FILE_HEADER_SIZE and size > expected:
            warnings.append(f"{name}: the BLF header was never finalised (the logger did not "
                            "stop cleanly): frames at the end may be missing")
