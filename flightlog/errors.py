"""Errors and non-fatal issues found while reading a flight log."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger("flightlog")


class LogError(Exception):
    """A flight log cannot be used: the message names the file (and line or field)."""

    def __init__(self, path: Path | str, message: str):
        self.path = Path(path)
        super().__init__(f"{self.path}: {message}")


@dataclass(frozen=True)
class LogIssue:
    """A recoverable problem in a log (the data was skipped or repaired).

    kind: short machine-readable tag (missing_image, nan_sample, non_monotonic,
    duplicate_timestamp, truncated_line, unreadable_image, ...).
    """

    kind: str
    path: Path
    message: str
    t_ns: int | None = None

    def __str__(self) -> str:
        when = f" at t_ns={self.t_ns}" if self.t_ns is not None else ""
        return f"{self.path}{when}: {self.message} [{self.kind}]"


class IssueList(list[LogIssue]):
    """Issues collected while reading; each is also logged as a warning once."""

    def add(self, kind: str, path: Path | str, message: str, t_ns: int | None = None) -> LogIssue:
        issue = LogIssue(kind, Path(path), message, t_ns)
        self.append(issue)
        log.warning("%s", issue)
        return issue
