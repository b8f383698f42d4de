"""Loop closing over a recorded flight log and a VIO trajectory (batch), and the output files.

result = run_log("LOGDIR", read_tum("traj.tum"))      # uses traj.vio.npz beside it if given
write_outputs(result, slam, "traj_slam.tum")          # + .keyframes.tum, .g2o, .loops.json
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import gtsam
import numpy as np

from flightlog import FlightLog, LogError, Trajectory, read_gray, write_tum
from slam.config import SlamConfig
from slam.features import StereoRig
from slam.system import LoopClosingSlam, SlamResult
from slam.vocabulary import Vocabulary

_MATCH_TOLERANCE_NS = 1_000_000


def load_vio_states(path: Path | str, traj: Trajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Per-pose relative motion T_prev_cur (N, 4, 4), its covariance cov_rel (N, 6, 6) and the
    reset flags (N,) from the VIO's side file (vio/result.py: `<stem>.vio.npz`), aligned with
    `traj`; None if absent. NaN rows (first frame, resets) mean no relative motion."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            t_ns, T, cov = data["t_ns"], data["T_prev_cur"], data["cov_rel"]
            reset = data["reset"].astype(bool) if "reset" in data.files else np.zeros(len(t_ns), bool)
    except (OSError, ValueError, KeyError) as exc:
        raise LogError(path, f"not a VIO state file with t_ns, T_prev_cur and cov_rel ({exc})") from exc
    if T.shape[1:] != (4, 4) or cov.shape[1:] != (6, 6) or len(T) != len(t_ns) or len(cov) != len(t_ns):
        raise LogError(path, "fields T_prev_cur (N,4,4) and cov_rel (N,6,6) must match t_ns (N,)")
    idx = np.searchsorted(t_ns, traj.t_ns)
    idx = np.clip(idx, 0, len(t_ns) - 1)
    if not np.array_equal(t_ns[idx], traj.t_ns):
        raise LogError(path, "VIO state times do not match the trajectory's")
    return T[idx], cov[idx], reset[idx]


def stereo_rig(log: FlightLog) -> StereoRig:
    names = log.camera_names
    if "cam0" not in names or "cam1" not in names:
        raise LogError(log.mav0, "loop closing needs a stereo pair (cam0 and cam1)")
    return StereoRig(log.camera("cam0"), log.camera("cam1"))


def run_log(
    log: FlightLog | Path | str,
    vio: Trajectory,
    *,
    vio_states: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    vocabulary: Vocabulary | None = None,
    cfg: SlamConfig | None = None,
    on_frame: Callable[[int, int], None] | None = None,
) -> tuple[SlamResult, LoopClosingSlam]:
    """Run loop closing over every stereo frame of `log` that has a VIO pose.

    Unreadable images are recorded in the log's issues and skipped (the VIO pose still
    enters the corrected trajectory). With `cfg.fixes.enabled` the log's telemetry positions
    join the final solve (slam/fixes.py).
    """
    log = log if isinstance(log, FlightLog) else FlightLog.open(log)
    if len(vio) == 0:
        raise ValueError("the VIO trajectory is empty")
    slam = LoopClosingSlam(stereo_rig(log), vocabulary or Vocabulary.default(), cfg)
    pairs = log.stereo_pairs()
    times = np.array([p.t_ns for p in pairs], dtype=np.int64)
    idx = np.searchsorted(times, vio.t_ns)
    T_all = vio.matrices()
    for n, (t, i) in enumerate(zip(vio.t_ns, idx, strict=True)):
        if on_frame is not None:
            on_frame(n, len(vio))
        j = None
        for c in (i - 1, i):
            if 0 <= c < len(times) and abs(int(times[c]) - int(t)) <= _MATCH_TOLERANCE_NS:
                j = c
        if j is None:
            continue
        try:
            left, right = read_gray(pairs[j].left), read_gray(pairs[j].right)
        except LogError as exc:
            log.issues.add("unreadable_image", exc.path, "image unreadable; frame skipped by slam", int(t))
            continue
        T_prev_cur = cov_rel = None
        reset = False
        if vio_states is not None:
            T_prev_cur, cov_rel, reset = vio_states[0][n], vio_states[1][n], bool(vio_states[2][n])
        slam.process(int(t), left, right, T_all[n], T_prev_cur, cov_rel, reset)
    if slam.cfg.fixes.enabled:
        slam.fuse_fixes(log)
    return slam.result(vio), slam


def write_outputs(result: SlamResult, slam: LoopClosingSlam, out: Path | str) -> dict[str, Path]:
    """The corrected trajectory (TUM) at `out`, and beside it the optimised key frames
    (`<stem>.keyframes.tum`), the pose graph (`<stem>.g2o`) and the loops (`<stem>.loops.json`)."""
    out = Path(out)
    write_tum(out, result.corrected)
    paths = {"trajectory": out}
    paths["keyframes"] = out.with_name(out.stem + ".keyframes.tum")
    if len(result.keyframe_t_ns):
        write_tum(paths["keyframes"], result.keyframes_optimised)
        paths["g2o"] = out.with_name(out.stem + ".g2o")
        slam.graph.write_g2o(paths["g2o"])
    paths["loops"] = out.with_name(out.stem + ".loops.json")

    def loop_json(m):
        return {
            "old": m.old_id,
            "query": m.query_id,
            "old_t_ns": int(result.keyframe_t_ns[m.old_id]),
            "query_t_ns": int(result.keyframe_t_ns[m.query_id]),
            "inliers": m.n_inliers,
            "T_old_query": m.T_old_query.matrix().tolist(),
        }

    summary = {
        "keyframes": len(result.keyframe_t_ns),
        "counts": result.counts.__dict__,
        "accepted": [loop_json(m) for m in result.accepted],
        "confirmed": [loop_json(m) for m in result.confirmed],
        "timings_ms_per_keyframe": result.timings.mean(),
        "telemetry_fixes": None if result.fixes is None else result.fixes.to_dict(),
    }
    paths["loops"].write_text(json.dumps(summary, indent=1))
    return paths


def training_images(logs: list[Path | str], frame_step: int = 5, cameras: tuple[str, ...] = ("cam0", "cam1")):
    """Every `frame_step`-th image of the given cameras of each log, as 8-bit grayscale arrays.

    Unreadable images are skipped (and recorded in that log's issues)."""
    for path in logs:
        log = FlightLog.open(path)
        for cam in cameras:
            if cam not in log.camera_names:
                continue
            stream = log.images(cam)
            for i in range(0, len(stream), max(int(frame_step), 1)):
                try:
                    yield stream.read(i)
                except LogError as exc:
                    log.issues.add(
                        "unreadable_image", exc.path, "image unreadable; not used for the vocabulary"
                    )


def count_training_images(
    logs: list[Path | str], frame_step: int = 5, cameras: tuple[str, ...] = ("cam0", "cam1")
):
    total = 0
    for path in logs:
        log = FlightLog.open(path)
        for cam in cameras:
            if cam in log.camera_names:
                total += len(range(0, len(log.images(cam)), max(int(frame_step), 1)))
    return total


def live_iter(
    log: FlightLog | Path | str,
    estimates,
    *,
    vocabulary: Vocabulary | None = None,
    cfg: SlamConfig | None = None,
    slam: LoopClosingSlam | None = None,
):
    """Live mode: correct a stream of VIO estimates as they arrive.

    estimates: iterable of objects with `t_ns`, `T_world_imu` (4x4), `T_prev_cur`, `cov_rel` and
    optionally `reset` (vio.VioEstimate, e.g. from `vio.run_iter(log)`).
    Yields (t_ns, corrected T_world_body 4x4).
    Pass `slam` to keep the system for its result afterwards.
    """
    log = log if isinstance(log, FlightLog) else FlightLog.open(log)
    slam = slam or LoopClosingSlam(stereo_rig(log), vocabulary or Vocabulary.default(), cfg)
    pairs = {p.t_ns: p for p in log.stereo_pairs()}
    for est in estimates:
        pair = pairs.get(int(est.t_ns))
        T = np.asarray(est.T_world_imu, dtype=np.float64)
        if pair is None:
            yield int(est.t_ns), slam.live.correct(gtsam.Pose3(T)).matrix()
            continue
        try:
            left, right = read_gray(pair.left), read_gray(pair.right)
        except LogError as exc:
            log.issues.add(
                "unreadable_image", exc.path, "image unreadable; frame skipped by slam", int(est.t_ns)
            )
            yield int(est.t_ns), slam.live.correct(gtsam.Pose3(T)).matrix()
            continue
        reset = bool(getattr(est, "reset", False))
        corrected = slam.process(int(est.t_ns), left, right, T, est.T_prev_cur, est.cov_rel, reset)
        yield int(est.t_ns), corrected.matrix()
