"""The resumable stage runner: skip when unchanged, rerun when inputs or options change."""

from __future__ import annotations

from pathlib import Path

import pytest

from bridgescan.pipeline.stages import Stage, StageError, StageRunner


def _copy_stage(src: Path, dst: Path, calls: list[str], options: dict | None = None) -> Stage:
    def run() -> None:
        calls.append(src.name)
        dst.write_text(src.read_text().upper())

    return Stage("copy", run, inputs=[src], outputs=[dst], options=options or {})


def test_skips_unchanged_and_reruns_on_change(tmp_path: Path) -> None:
    src, dst = tmp_path / "in.txt", tmp_path / "out.txt"
    src.write_text("a")
    calls: list[str] = []
    assert StageRunner(tmp_path).run(_copy_stage(src, dst, calls)).status == "ran"
    assert StageRunner(tmp_path).run(_copy_stage(src, dst, calls)).status == "skipped"
    src.write_text("b")
    assert StageRunner(tmp_path).run(_copy_stage(src, dst, calls)).status == "ran"
    assert dst.read_text() == "B"
    assert StageRunner(tmp_path).run(_copy_stage(src, dst, calls, {"k": 1})).status == "ran"
    dst.unlink()
    assert StageRunner(tmp_path).run(_copy_stage(src, dst, calls, {"k": 1})).status == "ran"
    assert StageRunner(tmp_path, force=["copy"]).run(_copy_stage(src, dst, calls, {"k": 1})).status == "ran"
    assert len(calls) == 5


def test_failure_names_stage_and_input_and_keeps_earlier_outputs(tmp_path: Path) -> None:
    src, mid = tmp_path / "in.txt", tmp_path / "mid.txt"
    src.write_text("a")
    calls: list[str] = []

    def broken() -> None:
        raise ValueError("bad pixel row 7")

    runner = StageRunner(tmp_path)
    runner.run(_copy_stage(src, mid, calls))
    with pytest.raises(StageError) as err:
        runner.run(Stage("detect", broken, inputs=[mid], outputs=[tmp_path / "det.jsonl"]))
    assert "detect" in str(err.value) and "mid.txt" in str(err.value) and "bad pixel row 7" in str(err.value)
    assert mid.read_text() == "A"
    # the failed stage has no fingerprint, the good one is still current
    assert StageRunner(tmp_path).run(_copy_stage(src, mid, calls)).status == "skipped"


def test_stage_that_forgets_an_output_fails(tmp_path: Path) -> None:
    with pytest.raises(StageError, match="did not write"):
        StageRunner(tmp_path).run(Stage("lazy", lambda: None, outputs=[tmp_path / "never.txt"]))
