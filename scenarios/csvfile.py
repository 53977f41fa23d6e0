"""Reading the project's CSV inputs (the scenario file and its targets file) with the same
rules and the same one-line errors: the file, then the row and the column."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterator
from pathlib import Path

from cosim.errors import UserError
from cosim.files import NotRegularFileError, read_regular_text


def read_rows(p: Path, kind: str, error: type[UserError]) -> list[list[str]]:
    """The rows of the CSV file ``p`` (a ``kind`` such as ``scenario file``); every problem
    is one ``error`` naming the file.  A byte-order mark (Excel) is not data."""
    try:
        text = read_regular_text(p, "utf-8-sig")
    except NotRegularFileError:
        raise error(f"{p}: not a regular file") from None
    except FileNotFoundError:
        raise error(f"{p}: no such {kind}") from None
    except UnicodeDecodeError as e:
        raise error(f"{p}: not a UTF-8 text file ({e.reason} at byte {e.start})") from None
    except IsADirectoryError:
        raise error(f"{p}: is a directory, not a {kind}") from None
    except OSError as e:
        raise error(f"{p}: cannot be read ({e.strerror})") from None
    try:
        rows = list(csv.reader(io.StringIO(text, newline="")))
    except csv.Error as e:
        raise error(f"{p}: not a readable CSV file ({e})") from None
    if not rows:
        raise error(f"{p}: the file is empty (expected a header row)")
    _one_line_cells(p, rows, error)
    return rows


def _one_line_cells(p: Path, rows: list[list[str]], error: type[UserError]) -> None:
    """A quoted line break inside a cell (``"10\n0"``) is no number and no name: refused, so
    that no reader joins it into another value (the rows above it are one line each, so the
    row number is the file's line)."""
    for line, raw in enumerate(rows, start=1):
        for i, cell in enumerate(raw):
            if "\n" in cell or "\r" in cell:
                col = rows[0][i].strip() if line > 1 and i < len(rows[0]) else f"{i + 1}"
                raise error(f"{p}: row {line}: column {col}: a quoted cell spans lines "
                            f"({cell!r}); write it on one line")


def number(where: str, col: str, text: str, error: type[UserError]) -> float:
    """The finite number in cell ``text`` of column ``col``; else one ``error`` naming
    ``where`` (file and row) and the column."""
    try:
        x = float(text)
    except ValueError:
        raise error(f"{where}: column {col}: cannot parse {text!r} as a number") from None
    if not math.isfinite(x):
        raise error(f"{where}: column {col}: {text!r} is not a finite number")
    return x


def records(p: Path, rows: list[list[str]], header: list[str], error: type[UserError]
            ) -> Iterator[tuple[int, dict[str, str]]]:
    """The data rows below ``header`` as ``(line, {column: stripped cell})``, blank rows
    skipped, missing trailing cells blank; a row with more cells than the header is one
    ``error`` naming the file and the row."""
    for line, raw in enumerate(rows[1:], start=2):
        if not raw or all(not c.strip() for c in raw):
            continue
        if len(raw) > len(header):
            raise error(f"{p}: row {line}: {len(raw)} fields but the header has "
                        f"{len(header)}")
        yield line, {h: (raw[i].strip() if i < len(raw) else "") for i, h in enumerate(header)}
