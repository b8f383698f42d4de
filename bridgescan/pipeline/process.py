"""`bridgescan process LOGDIR --out DIR`: every perception stage on a flight log, resumable.

    vio -> slam -> detect -> register (+ defect evaluation) -> review -> report -> evaluate

Each stage is a small function over files in the output folder (names in
`Outputs`); `StageRunner` skips a stage whose inputs and options are unchanged.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

from bridgescan.pipeline.config import PipelineConfig
from bridgescan.pipeline.stages import Stage, StageResult, StageRunner

log = logging.getLogger("bridgescan.pipeline")


@dataclass(frozen=True)
class Outputs:
    """The files of a processed flight, all inside one folder."""

    root: Path

    @property
    def traj_vio(self) -> Path:
        return self.root / "traj_vio.tum"

    @property
    def vio_states(self) -> Path:
        return self.root / "traj_vio.vio.npz"

    @property
    def traj_slam(self) -> Path:
        return self.root / "traj_slam.tum"

    @property
    def detections(self) -> Path:
        return self.root / "detections.jsonl"

    @property
    def detect_summary(self) -> Path:
        return self.root / "detect_summary.json"

    @property
    def registration(self) -> Path:
        return self.root / "registration.json"

    @property
    def map_ply(self) -> Path:
        return self.root / "map.ply"

    @property
    def geojson(self) -> Path:
        return self.root / "defects.geojson"

    @property
    def defects_csv(self) -> Path:
        return self.root / "defects.csv"

    @property
    def recording(self) -> Path:
        return self.root / "inspection.rrd"

    @property
    def report(self) -> Path:
        return self.root / "report.html"

    @property
    def evaluation(self) -> Path:
        return self.root / "evaluation.json"

    @property
    def log_file(self) -> Path:
        return self.root / "bridgescan.log"

    def trajectory(self, cfg: PipelineConfig) -> Path:
        """The trajectory registration uses: loop-closed when the slam stage runs."""
        return self.traj_slam if cfg.stages.slam else self.traj_vio


def default_model(out: Outputs, cfg: PipelineConfig) -> Path:
    """The classifier: the configured file, else one trained into the output folder, else the
    compact model shipped with deepinspect (its bytes are part of the detect stage's fingerprint)."""
    if cfg.model is not None:
        return Path(cfg.model)
    trained = out.root / "model" / "model.pt"
    if trained.is_file():
        return trained
    from deepinspect.checkpoint import DEFAULT_MODEL

    return Path(DEFAULT_MODEL)


def build_stages(log_dir: Path, out: Outputs, cfg: PipelineConfig) -> list[Stage]:
    log_dir = Path(log_dir)
    model = default_model(out, cfg)
    traj = out.trajectory(cfg)
    stages = [
        Stage(
            "vio",
            lambda: _run_vio(log_dir, out, cfg),
            [log_dir],
            [out.traj_vio, out.vio_states],
            cfg.section("vio"),
            "stereo MSCKF visual-inertial odometry",
        ),
    ]
    if cfg.stages.slam:
        stages.append(
            Stage(
                "slam",
                lambda: _run_slam(log_dir, out, cfg),
                [log_dir, out.traj_vio, out.vio_states],
                [out.traj_slam],
                cfg.section("slam"),
                "loop closure and pose-graph optimisation",
            )
        )
    stages += [
        Stage(
            "detect",
            lambda: _run_detect(log_dir, out, cfg, model),
            [log_dir, model],
            [out.detections, out.detect_summary],
            cfg.section("detect") | {"model": str(model)},
            "sliding-window defect classification",
        ),
        Stage(
            "register",
            lambda: _run_register(log_dir, out, cfg, traj),
            [log_dir, traj, out.detections],
            [out.registration, out.map_ply, out.geojson, out.defects_csv],
            cfg.section("registration") | {"evaluate": cfg.stages.evaluate},
            "map fusion, defect registration and measurement",
        ),
    ]
    if cfg.stages.review:
        stages.append(
            Stage(
                "review",
                lambda: _run_review(out),
                [out.registration, out.map_ply, traj],
                [out.recording],
                {},
                "Rerun recording",
            )
        )
    if cfg.stages.report:
        stages.append(
            Stage(
                "report",
                lambda: _run_report(out),
                [out.registration, out.map_ply, traj],
                [out.report],
                {},
                "HTML report",
            )
        )
    if cfg.stages.evaluate:
        stages.append(
            Stage(
                "evaluate",
                lambda: _run_evaluate(log_dir, out, cfg),
                [log_dir, out.traj_vio, traj, out.registration],
                [out.evaluation],
                {},
                "trajectory and defect errors against ground truth",
            )
        )
    return stages


def process(
    log_dir: Path | str,
    out_dir: Path | str,
    cfg: PipelineConfig | None = None,
    *,
    force: tuple[str, ...] = (),
    on_event=None,
) -> list[StageResult]:
    """Run every stage on `log_dir`, writing into `out_dir`; returns what each stage did."""
    cfg = cfg or PipelineConfig()
    out = Outputs(Path(out_dir))
    out.root.mkdir(parents=True, exist_ok=True)
    (out.root / "pipeline.yaml").write_text(cfg.to_yaml())
    runner = StageRunner(out.root, force=force, on_event=on_event)
    runner.run_all(build_stages(Path(log_dir), out, cfg))
    return runner.results


# ------------------------------------------------------------------ stages
def _run_vio(log_dir: Path, out: Outputs, cfg: PipelineConfig) -> None:
    from threadpoolctl import threadpool_limits

    import vio
    from flightlog import FlightLog

    with threadpool_limits(limits=1, user_api="blas"):
        result = vio.run(FlightLog.open(log_dir), cfg.vio, progress=True)
    if not result.estimates:
        raise RuntimeError("the VIO produced no estimate (it could not initialise)")
    result.write(out.traj_vio)
    log.info("vio: %d estimates from %d frames", len(result), result.frames_in)


def _run_slam(log_dir: Path, out: Outputs, cfg: PipelineConfig) -> None:
    from flightlog import FlightLog, read_tum
    from slam import Vocabulary, load_vio_states, run_log, write_outputs

    traj = read_tum(out.traj_vio)
    states = load_vio_states(out.vio_states, traj)
    result, system = run_log(
        FlightLog.open(log_dir), traj, vio_states=states, vocabulary=Vocabulary.default(), cfg=cfg.slam
    )
    write_outputs(result, system, out.traj_slam)
    fixes = result.fixes.n_fixes if result.fixes is not None else 0
    log.info(
        "slam: %d key frames, %d loops accepted, %d with an RTK telemetry fix",
        len(result.keyframe_t_ns),
        len(result.accepted),
        fixes,
    )


def _run_detect(log_dir: Path, out: Outputs, cfg: PipelineConfig, model: Path) -> None:
    from deepinspect.detect import detect_log

    summary = detect_log(log_dir, out.detections, model, cfg.detect)
    doc = {
        "model": summary.model,
        "frames": summary.frames,
        "windows": summary.windows,
        "defect_windows": summary.defect_windows,
        "depth_mode": summary.depth_mode,
        "skipped": summary.skipped,
    }
    out.detect_summary.write_text(json.dumps(doc, indent=1))
    log.info(
        "detect: %s; %d frames, defect windows %s", summary.model, summary.frames, summary.defect_windows
    )


def _run_register(log_dir: Path, out: Outputs, cfg: PipelineConfig, traj: Path) -> None:
    from flightlog import FlightLog
    from registration import evaluate, register, write_outputs

    flight = FlightLog.open(log_dir)
    result = register(flight, traj, out.detections, cfg.registration, progress=True)
    extra: dict = {"trajectory": str(traj.resolve())}
    truth = flight.defects_truth() if cfg.stages.evaluate else None
    if truth is not None:
        extra["evaluation"] = evaluate(result, truth).summary
    write_outputs(out.root, result, extra)
    log.info("register: %d defects", len(result.defects))


def _run_review(out: Outputs) -> None:
    from bridgescan.review import load_outputs, write_recording

    write_recording(load_outputs(out.root))


def _run_report(out: Outputs) -> None:
    from bridgescan.report import write_report
    from bridgescan.review import load_outputs

    write_report(load_outputs(out.root))


def _run_evaluate(log_dir: Path, out: Outputs, cfg: PipelineConfig) -> None:
    from flightlog import FlightLog, read_tum
    from vio import evaluate_trajectory

    flight = FlightLog.open(log_dir)
    doc: dict = {"log": str(log_dir)}
    if flight.has_groundtruth:
        gt = flight.groundtruth.trajectory
        doc["vio"] = evaluate_trajectory(read_tum(out.traj_vio), gt).to_dict()
        if cfg.stages.slam:
            doc["slam"] = evaluate_trajectory(read_tum(out.traj_slam), gt).to_dict()
    registration = json.loads(out.registration.read_text())
    if "evaluation" in registration:
        doc["defects"] = registration["evaluation"]
    out.evaluation.write_text(json.dumps(doc, indent=1))
