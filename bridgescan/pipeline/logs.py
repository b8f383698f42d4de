"""Logging for pipeline runs: everything to `<out>/bridgescan.log`, warnings to the console; and
the way a command reports a failed or interrupted run."""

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
    console.addFilter(lambda record: not getattr(record, "file_only", False))  # shown another way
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


@contextlib.contextmanager
def resumable_run(log_file: Path, console, out_dir: Path) -> Iterator[logging.Logger]:
    """`run_logging`, and a stage failure or Ctrl-C turned into a message and an exit code
    (1, 130): earlier stages' outputs stay in `out_dir`, so the same command resumes."""
    import typer

    from bridgescan.pipeline.stages import StageError
    from flightlog import LogError

    with run_logging(log_file) as log:
        try:
            yield log
        except (StageError, LogError) as exc:
            log.error("%s", exc, extra={"file_only": True})
            console.print(f"[red]error:[/red] {exc}")
            console.print(f"earlier stages' outputs are kept in {out_dir}; rerun to resume")
            raise typer.Exit(1) from exc
        except KeyboardInterrupt:
            console.print(f"interrupted: finished stages are kept in {out_dir}; rerun to resume")
            raise typer.Exit(130) from None
