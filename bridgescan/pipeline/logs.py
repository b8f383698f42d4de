"""Logging for pipeline runs: everything to `<out>/bridgescan.log`, warnings to the console."""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def run_logging(log_file: Path, console_level: int = logging.WARNING) -> Iterator[logging.Logger]:
    """Route the root logger to a file (INFO and up) and the console (console_level and up)."""
    from rich.logging import RichHandler

    log_file.parent.mkdir(parents=True, exist_ok=True)
    root = logging.getLogger()
    file_handler = logging.FileHandler(log_file, mode="a")
    file_handler.setLevel(logging.INFO)
    file_handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    console = RichHandler(level=console_level, show_path=False, show_time=False, markup=False)
    old_level = root.level
    root.setLevel(logging.INFO)
    root.addHandler(file_handler)
    root.addHandler(console)
    logging.captureWarnings(True)
    try:
        yield logging.getLogger("bridgescan")
    finally:
        logging.captureWarnings(False)
        root.removeHandler(file_handler)
        root.removeHandler(console)
        root.setLevel(old_level)
        file_handler.close()
