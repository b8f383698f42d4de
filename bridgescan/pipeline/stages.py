"""Resumable stages: a stage runs only when its inputs, options or outputs changed.

Each stage declares the files it reads and writes. After a successful run its
fingerprint (content hashes of the inputs, a hash of its options, the code
version) is stored in `<out>/.stages/<name>.json`; the next run skips the stage
when the fingerprint matches and every output still exists. Outputs are written
by the stage itself, so a failed or interrupted stage leaves no fingerprint and
is run again, while earlier stages keep their results.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from bridgescan import __version__

StageFn = Callable[[], None]


class StageError(RuntimeError):
    """A stage failed: names the stage, the input it was working on and why."""

    def __init__(self, stage: str, inputs: Sequence[Path], reason: str):
        self.stage = stage
        self.inputs = list(inputs)
        self.reason = reason
        where = ", ".join(str(p) for p in self.inputs) or "(no input files)"
        super().__init__(f"stage '{stage}' failed on {where}: {reason}")


@dataclass
class Stage:
    name: str
    run: StageFn
    inputs: list[Path] = field(default_factory=list)  # files or folders read
    outputs: list[Path] = field(default_factory=list)  # files written
    options: dict = field(default_factory=dict)  # everything that changes the result
    description: str = ""


@dataclass
class StageResult:
    name: str
    status: str  # "ran", "skipped", "failed"
    seconds: float
    message: str = ""


def _hash_path(path: Path, h: hashlib._Hash) -> None:
    """Hash a file's bytes, or a folder's file names, sizes and modification times (logs are large)."""
    if path.is_file():
        with path.open("rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    elif path.is_dir():
        for p in sorted(path.rglob("*")):
            if p.is_file():
                st = p.stat()
                h.update(f"{p.relative_to(path)}:{st.st_size}:{st.st_mtime_ns}\n".encode())
    else:
        h.update(b"<missing>")


def fingerprint(stage: Stage) -> str:
    h = hashlib.sha256()
    h.update(f"{stage.name}|{__version__}|".encode())
    h.update(json.dumps(stage.options, sort_keys=True, default=str).encode())
    for p in stage.inputs:
        h.update(f"|{p}|".encode())
        _hash_path(Path(p), h)
    return h.hexdigest()


class StageRunner:
    """Runs stages in order, skipping those whose fingerprint is unchanged."""

    def __init__(
        self, out_dir: Path, *, force: Sequence[str] = (), on_event: Callable[[str], None] | None = None
    ):
        self.out_dir = Path(out_dir)
        self.state_dir = self.out_dir / ".stages"
        self.force = set(force)
        self.results: list[StageResult] = []
        self._emit = on_event or (lambda msg: None)

    def _state_path(self, name: str) -> Path:
        return self.state_dir / f"{name}.json"

    def is_current(self, stage: Stage) -> bool:
        path = self._state_path(stage.name)
        if stage.name in self.force or not path.is_file():
            return False
        try:
            saved = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            return False
        return saved.get("fingerprint") == fingerprint(stage) and all(Path(p).exists() for p in stage.outputs)

    def run(self, stage: Stage) -> StageResult:
        if self.is_current(stage):
            result = StageResult(stage.name, "skipped", 0.0, "inputs unchanged")
            self._emit(f"[{stage.name}] up to date, skipped")
            self.results.append(result)
            return result
        self._state_path(stage.name).unlink(missing_ok=True)
        self._emit(f"[{stage.name}] {stage.description or 'running'}")
        t0 = time.perf_counter()
        try:
            stage.run()
        except StageError:
            self.results.append(StageResult(stage.name, "failed", time.perf_counter() - t0))
            raise
        except KeyboardInterrupt:
            self.results.append(StageResult(stage.name, "failed", time.perf_counter() - t0, "interrupted"))
            raise
        except Exception as exc:
            self.results.append(StageResult(stage.name, "failed", time.perf_counter() - t0, str(exc)))
            raise StageError(stage.name, stage.inputs, f"{type(exc).__name__}: {exc}") from exc
        missing = [str(p) for p in stage.outputs if not Path(p).exists()]
        if missing:
            self.results.append(StageResult(stage.name, "failed", time.perf_counter() - t0))
            raise StageError(stage.name, stage.inputs, f"did not write {', '.join(missing)}")
        seconds = time.perf_counter() - t0
        self.state_dir.mkdir(parents=True, exist_ok=True)
        self._state_path(stage.name).write_text(
            json.dumps(
                {
                    "fingerprint": fingerprint(stage),
                    "seconds": seconds,
                    "outputs": [str(p) for p in stage.outputs],
                }
            )
        )
        result = StageResult(stage.name, "ran", seconds)
        self.results.append(result)
        self._emit(f"[{stage.name}] done in {seconds:.1f} s")
        return result

    def run_all(self, stages: Sequence[Stage]) -> list[StageResult]:
        for stage in stages:
            self.run(stage)
        return self.results
