"""The paper's Tables 1 and 2 (shipped as CSV, or read from ``$ORTHOFRIC_PAPER_DIR``) and the
plain-text comparison tables the studies print (ours beside the paper's)."""

from __future__ import annotations

import csv
import logging
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

logger = logging.getLogger(__name__)


def paper_dir() -> Path:
    """Folder of the paper's tables: $ORTHOFRIC_PAPER_DIR if set, else the copy shipped in
    ``orthofric/io/data`` (table1.csv and table2.csv: the paper's Tables 1 and 2, verbatim).

    Raises:
        FileNotFoundError: if $ORTHOFRIC_PAPER_DIR names a folder that does not exist.
    """
    env = os.environ.get("ORTHOFRIC_PAPER_DIR")
    folder = Path(env) if env else Path(__file__).resolve().parent / "data"
    if not folder.is_dir():
        raise FileNotFoundError(
            f"paper data folder {folder} (ORTHOFRIC_PAPER_DIR) not found; set "
            "ORTHOFRIC_PAPER_DIR to the folder holding table1.csv and table2.csv"
        )
    return folder


def _read_csv(name: str, first_column: str) -> tuple[list[str], list[list[str]]]:
    """Header and rows of a paper CSV file.

    The header is the comment line ``# <first_column>,...``; other comment (#) and blank
    lines are skipped.
    """
    path = paper_dir() / name
    if not path.is_file():
        raise FileNotFoundError(f"paper table {path} not found")
    header: list[str] = []
    data = []
    with path.open(newline="", encoding="utf-8") as f:
        for ln in f:
            text = ln.strip()
            if text.startswith("#"):
                cols = [c.strip() for c in text.lstrip("#").split(",")]
                if cols[0] == first_column:
                    header = cols
            elif text:
                data.append(text)
    if not header:
        raise ValueError(f"{path}: no header comment '# {first_column},...'")
    rows = [[c.strip() for c in row] for row in csv.reader(data)]
    for row in rows:
        if len(row) != len(header):
            raise ValueError(f"{path}: row {row} does not match header {header}")
    return header, rows


def _number(text: str) -> int | float:
    """Parse a table entry as int when it is one, else float."""
    try:
        return int(text)
    except ValueError:
        return float(text)


def paper_table1() -> dict[tuple[str, str, str], tuple[int | float, ...]]:
    """Table 1 of the paper: (example, constraints, quantity) -> values at levels 1..4.

    ``example`` is "all" or "1".."4", ``constraints`` "" (for "all"), "none", "circle" or
    "ellipse"; e.g. ``paper_table1()[("3", "ellipse", "hessian_multiplications")][0]`` is
    the count at level 1.
    """
    _, rows = _read_csv("table1.csv", "example")
    return {(r[0], r[1], r[2]): tuple(_number(v) for v in r[3:]) for r in rows}


def paper_table2() -> dict[str, dict[str, float]]:
    """Table 2 of the paper: friction case "a".."d" -> {"max_u1", "max_u2", "max_u3",
    "max_norm_u"}, maxima of the displacement in millimetres."""
    header, rows = _read_csv("table2.csv", "case")
    return {r[0]: {k: float(v) for k, v in zip(header[1:], r[1:], strict=True)} for r in rows}


def _cell(value: Any) -> str:
    """Text of one table entry: integers plain, floats to 6 significant digits, None as '-'."""
    if value is None:
        return "-"
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.6g}" if math.isfinite(value) else str(float(value))
    return str(value)


def format_comparison(rows: Sequence[Sequence[Any]], headers: Sequence[str]) -> str:
    """Format rows of (label, ours, paper, ...) as an aligned text table.

    The first column is left-aligned, the others right-aligned; floats get 6 significant
    digits and None prints as "-". Returns the table (header, rule, rows) without a final
    newline.

    Raises:
        ValueError: if a row's length differs from ``headers``.
    """
    if not headers:
        raise ValueError("headers must not be empty")
    text = [[str(h) for h in headers]]
    for i, row in enumerate(rows):
        if len(row) != len(headers):
            raise ValueError(f"rows[{i}] has {len(row)} entries, headers has {len(headers)}")
        text.append([_cell(v) for v in row])
    widths = [max(len(r[j]) for r in text) for j in range(len(headers))]

    def line(r: list[str]) -> str:
        cells = [r[0].ljust(widths[0])]
        cells += [c.rjust(w) for c, w in zip(r[1:], widths[1:], strict=False)]
        return "  ".join(cells).rstrip()

    rule = "  ".join("-" * w for w in widths)
    return "\n".join([line(text[0]), rule] + [line(r) for r in text[1:]])
