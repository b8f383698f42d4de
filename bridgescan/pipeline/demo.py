"""`bridgescan demo`: the whole inspection on the built-in simulator, from mission to report.

    simulate (world -> plan -> SITL flight over MAVLink, recorded) -> process (vio -> slam ->
    detect -> register -> review -> report -> evaluate)

Everything goes into one folder: the flight log in `OUT/log` (its plan and coverage in
`OUT/log/plan`), the processing outputs in `OUT` itself (see `Outputs`). The simulation is a
resumable stage like the others: a second run with the same settings reuses the recorded log.
Needs nothing outside the repository: the bridge, the vocabulary and the classifier are shipped.
"""

from __future__ import annotations

import csv
import json
import shutil
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

from bridgescan.pipeline.config import PipelineConfig
from bridgescan.pipeline.process import Outputs, process
from bridgescan.pipeline.stages import Stage, StageResult, StageRunner

DEMO_TIME_BUDGET_S = 600.0  # issue 9: the demo finishes within 10 minutes on 2 cores


@dataclass(frozen=True)
class DemoSettings:
    """What the simulated flight is: the world seed, the planner preset and the camera resolution."""

    seed: int = 0
    preset: str = "demo"
    camera_scale: float = 0.5  # 376x240: within the 10-minute budget on 2 cores (1.0: 752x480)
    elements: tuple[str, ...] = ()
    faces: tuple[str, ...] = ()


@dataclass
class DemoResult:
    out: Outputs
    log_dir: Path
    stages: list[StageResult] = field(default_factory=list)

    @property
    def plan_dir(self) -> Path:
        return self.log_dir / "plan"


def run_demo(
    out_dir: Path | str,
    settings: DemoSettings | None = None,
    cfg: PipelineConfig | None = None,
    *,
    force: Sequence[str] = (),
    on_event: Callable[[str], None] | None = None,
    console=None,
) -> DemoResult:
    """Fly the simulated inspection (unless already recorded with these settings) and process it."""
    settings = settings or DemoSettings()
    cfg = cfg or PipelineConfig()
    out = Outputs(Path(out_dir))
    out.root.mkdir(parents=True, exist_ok=True)
    log_dir = out.root / "log"
    runner = StageRunner(out.root, force=force, on_event=on_event)
    runner.run(
        Stage(
            "simulate",
            lambda: _simulate(log_dir, settings, console),
            [],
            [log_dir / "meta.yaml", log_dir / "mav0" / "imu0" / "data.csv"],
            asdict(settings),
            "SITL flight of the planned inspection over MAVLink, recorded",
        )
    )
    stages = runner.results + process(log_dir, out.root, cfg, force=tuple(force), on_event=on_event)
    return DemoResult(out, log_dir, stages)


def _simulate(log_dir: Path, settings: DemoSettings, console) -> None:
    from sim.inspection import simulate_inspection

    if log_dir.exists():  # an earlier, interrupted or different simulation: it is ours to replace
        shutil.rmtree(log_dir)
    simulate_inspection(
        log_dir,
        seed=settings.seed,
        preset=settings.preset,
        camera_scale=settings.camera_scale,
        elements=list(settings.elements) or None,
        faces=list(settings.faces) or None,
        console=console,
    )


@dataclass(frozen=True)
class CoverageSummary:
    target_m2: float
    covered_m2: float
    surfaces: int

    @property
    def share(self) -> float:
        return self.covered_m2 / self.target_m2 if self.target_m2 > 0 else 0.0


def read_coverage(plan_dir: Path) -> CoverageSummary | None:
    """Target and covered area of the planned surfaces, from the coverage CSV the planner writes beside
    the plan (`<plan>.coverage.csv`)."""
    files = sorted(Path(plan_dir).glob("*.coverage.csv"))
    if not files:
        return None
    target = covered = 0.0
    n = 0
    with files[0].open(newline="") as f:
        for row in csv.DictReader(f):
            target += float(row["area_m2"])
            covered += float(row["covered_m2"])
            n += 1
    return CoverageSummary(target, covered, n)


def read_detect_summary(out: Outputs) -> dict:
    try:
        return json.loads(out.detect_summary.read_text())
    except (OSError, json.JSONDecodeError):
        return {}
