"""Tolerant CSV reading for ASL `data.csv` files.

Rows are validated one by one: a malformed row is skipped and reported as an
issue (a cut last line is normal for a log whose writer was killed); a file
with no usable row at all is an error naming the file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flightlog.errors import IssueList, LogError


def read_header(path: Path) -> list[str]:
    """Column names from the first '#' line, units stripped (`w_RS_S_x [rad s^-1]` -> `w_RS_S_x`)."""
    with path.open() as f:
        first = f.readline()
    if not first.startswith("#"):
        return []
    return [c.strip().split(" [")[0].strip() for c in first.lstrip("#").strip().split(",")]


def read_rows(path: Path, n_cols: int, issues: IssueList, *, min_cols: int | None = None) -> list[list[str]]:
    """Rows of a comma-separated file with `n_cols` fields (comments skipped)."""
    if not path.is_file():
        raise LogError(path, "file not found")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise LogError(path, f"cannot read ({exc})") from exc
    lines = text.splitlines()
    complete_last = text.endswith("\n")
    rows: list[list[str]] = []
    lo = min_cols if min_cols is not None else n_cols
    for lineno, line in enumerate(lines, start=1):
        line = line.strip().rstrip("\r")
        if not line or line.startswith("#"):
            continue
        parts = [p.strip() for p in line.split(",")]
        if lineno == len(lines) and not complete_last:
            # A last line without its newline was cut while being written: even when it has all its
            # fields, its last value may be cut short, so it is never trusted.
            issues.add("truncated_line", path, f"line {lineno}: incomplete last line (no newline); skipped")
            continue
        if not (lo <= len(parts) <= n_cols):
            is_cut = lineno == len(lines) and not complete_last
            kind = "truncated_line" if is_cut else "malformed_line"
            issues.add(kind, path, f"line {lineno}: expected {n_cols} fields, got {len(parts)}; skipped")
            continue
        rows.append(parts)
    return rows


def parse_numeric(
    path: Path, rows: list[list[str]], issues: IssueList, *, what: str = "sample"
) -> tuple[np.ndarray, np.ndarray]:
    """(t_ns int64 (N,), values float64 (N, C)) with bad, NaN and non-increasing rows dropped."""
    t_list: list[int] = []
    v_list: list[list[float]] = []
    last_t: int | None = None
    for parts in rows:
        try:
            t = int(parts[0])
            vals = [float(p) for p in parts[1:]]
        except ValueError:
            issues.add("malformed_line", path, f"{what} with a non-numeric field {parts!r}; skipped")
            continue
        if not np.all(np.isfinite(vals)):
            issues.add("nan_sample", path, f"{what} has NaN/inf values; skipped", t)
            continue
        if last_t is not None and t <= last_t:
            kind = "duplicate_timestamp" if t == last_t else "non_monotonic"
            issues.add(kind, path, f"{what} time does not increase (previous {last_t}); skipped", t)
            continue
        t_list.append(t)
        v_list.append(vals)
        last_t = t
    if not t_list:
        raise LogError(path, f"no valid {what}s")
    return np.asarray(t_list, dtype=np.int64), np.asarray(v_list, dtype=np.float64)


def read_named_table(path: Path, issues: IssueList) -> dict[str, np.ndarray]:
    """A headed CSV as {column: array}; numeric columns become float64 (int64 for the timestamp)."""
    header = read_header(path)
    if not header:
        raise LogError(path, "missing '#' header line with column names")
    rows = read_rows(path, len(header), issues)
    if not rows:
        return {name: np.zeros(0) for name in header}
    columns = list(zip(*rows, strict=True))
    table: dict[str, np.ndarray] = {}
    for name, col in zip(header, columns, strict=True):
        try:
            arr = (
                np.asarray(col, dtype=np.int64) if name == "timestamp" else np.asarray(col, dtype=np.float64)
            )
        except ValueError:
            arr = np.asarray(col, dtype=object)
        table[name] = arr
    return table
