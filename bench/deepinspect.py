"""Deep-Inspector benchmark: accuracy by class on the CSSC source-photo test split for each initial
weight set (and the paper-style random file split), and dense vs naive sliding windows at 752x480,
every number next to its baseline measured in the same run.

    python bench/deepinspect.py                       # everything (long: trains one FVGG per init)
    python bench/deepinspect.py --only windows        # sliding-window speed only (a few minutes)
    python bench/deepinspect.py --only accuracy --inits hed,scratch --iterations 400

Training uses the shared trunk-feature cache (~/.cache/bridgescan/features), so a second run
re-uses the cached trunk outputs and costs the head training only.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
CSSC = REPO.parent / "shared" / "data" / "cssc" / "patches100"
PAPER_ACCURACY = 0.9336


def cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _table(title: str, header: list[str], rows: list[list]) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title=title)
    for h in header:
        t.add_column(h)
    for r in rows:
        t.add_row(*[f"{v:.4g}" if isinstance(v, float) else str(v) for v in r])
    Console().print(t)


# ----------------------------------------------------------------------------------- accuracy
def bench_accuracy(args, work: Path) -> list[dict]:
    from deepinspect.config import ImportConfig, SplitConfig, TrainConfig
    from deepinspect.dataset_import import import_folders
    from deepinspect.split import split_manifest
    from deepinspect.train import train
    from deepinspect.weights import available_inits

    manifest = work / "cssc.csv"
    if not manifest.is_file():
        m = import_folders(CSSC, ImportConfig(verify_images=False)).manifest
        split_manifest(m, SplitConfig(seed=0)).write(manifest)
    inits = args.inits.split(",") if args.inits else available_inits()
    results = []
    runs = [(init, "source") for init in inits]
    if not args.no_random_split:
        runs.append((inits[0], "file"))
    for init, by in runs:
        cfg = TrainConfig(
            init=init,
            iterations=args.iterations,
            cache_variants=args.variants,
            max_train_per_source_class=args.cap,
            threads=args.threads,
            split=SplitConfig(seed=0, by=by),
            cache_dir=args.cache_dir,
        )
        out = work / f"fvgg_{init}_{by}.pt"
        t0, c0 = time.time(), cpu_s()
        _, info = train([manifest], out, cfg, resplit=by == "file")
        wall, cpu = time.time() - t0, cpu_s() - c0
        test = info.metrics["test"]
        row = {
            "init": init,
            "split": by,
            "accuracy": test["accuracy"],
            "mean_class_accuracy": test["mean_class_accuracy"],
            "recall": {c: v["recall"] for c, v in test["per_class"].items()},
            "train_wall_s": wall,
            "train_cpu_s": cpu,
            "n_test": test["n"],
            "model": str(out),
        }
        results.append(row)
        print(json.dumps(row), flush=True)
    _table(
        f"FVGG on CSSC ({args.iterations} iterations x 40; paper: {PAPER_ACCURACY:.2%} on a random split)",
        [
            "init",
            "split",
            "accuracy",
            "mean class acc",
            "no_defect",
            "crack",
            "spalling",
            "train wall s",
            "train cpu s",
            "vs paper",
        ],
        [
            [
                r["init"],
                r["split"],
                r["accuracy"],
                r["mean_class_accuracy"],
                r["recall"]["no_defect"],
                r["recall"]["crack"],
                r["recall"]["spalling"],
                r["train_wall_s"],
                r["train_cpu_s"],
                f"{r['mean_class_accuracy'] - PAPER_ACCURACY:+.2%}",
            ]
            for r in results
        ],
    )
    return results


# ------------------------------------------------------------------------------------ windows
def _frame(h: int = 480, w: int = 752) -> np.ndarray:
    import cv2

    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.integers(60, 200, (h, w), dtype=np.uint8), (0, 0), 2.0)
    cv2.line(img, (40, 100), (700, 380), 25, 3)
    return img


def bench_windows(args) -> list[dict]:
    from deepinspect.checkpoint import DEFAULT_MODEL, load_model
    from deepinspect.compact import CompactNet
    from deepinspect.dense import FVGG_CONTEXT_PX, DenseClassifier, to_tensor
    from deepinspect.model import FVGG

    frame = _frame()
    x = to_tensor(frame)
    rows = []

    def timed(fn, repeat: int = 1) -> tuple[float, object]:
        out = fn()  # warm-up
        t0 = time.perf_counter()
        for _ in range(repeat):
            out = fn()
        return (time.perf_counter() - t0) / repeat, out

    torch.set_num_threads(args.threads)
    fvgg = FVGG.from_init("auto").eval()
    d = DenseClassifier(fvgg, 100)
    t_dense, (p, _grid) = timed(lambda: d.prob_map(x))
    n_win = p.shape[0] * p.shape[1]
    # naive: a sample of windows one by one (with the context that makes them equal), extrapolated
    rng = np.random.default_rng(0)
    pick = [
        (int(i), int(j))
        for i, j in zip(
            rng.integers(0, p.shape[0], args.naive_windows),
            rng.integers(0, p.shape[1], args.naive_windows),
            strict=True,
        )
    ]
    t0 = time.perf_counter()
    err = 0.0
    for i, j in pick:
        y0, x0 = i * 32, j * 32
        m = FVGG_CONTEXT_PX
        cy, cx = max(0, y0 - m), max(0, x0 - m)
        crop = x[..., cy : min(x.shape[2], y0 + 100 + m), cx : min(x.shape[3], x0 + 100 + m)]
        with torch.no_grad():
            pool5 = d._fvgg_pool5(crop)
            cell = pool5[..., (y0 - cy) // 32 : (y0 - cy) // 32 + 3, (x0 - cx) // 32 : (x0 - cx) // 32 + 3]
            q = torch.softmax(d._fvgg_fc_convs(cell)[0, :, 0, 0], 0).numpy()
        err = max(err, float(np.abs(q - p[i, j]).max()))
    t_naive = (time.perf_counter() - t0) / len(pick) * n_win
    # bare 100x100 crops (no context: not the same numbers, but the usual naive baseline)
    crops = torch.cat([x[..., i * 32 : i * 32 + 100, j * 32 : j * 32 + 100] for i, j in pick])
    t_bare, _ = timed(lambda: d.crop_prob(crops))
    t_bare = t_bare / len(pick) * n_win
    rows.append(
        {
            "model": "FVGG fp32",
            "windows": n_win,
            "dense_s": t_dense,
            "naive_s": t_naive,
            "speedup": t_naive / t_dense,
            "max_abs_diff": err,
            "bare_crop_s": t_bare,
            "speedup_vs_bare": t_bare / t_dense,
            "threads": args.threads,
        }
    )
    if DEFAULT_MODEL.is_file():
        compact, _ = load_model(None)
    else:
        compact = CompactNet().eval()
    for threads in sorted({1, args.threads}):
        torch.set_num_threads(threads)
        dc = DenseClassifier(compact)
        t_dense, (pc, gc) = timed(lambda dc=dc: dc.prob_map(x), repeat=5)
        crops = torch.cat([x[..., y : y + 64, xx : xx + 64] for y in gc.y0 for xx in gc.x0])
        t_naive, qc = timed(lambda dc=dc, crops=crops: dc.crop_prob(crops))
        err = float(np.abs(qc.reshape(pc.shape) - pc).max())
        rows.append(
            {
                "model": "compact",
                "windows": int(pc.shape[0] * pc.shape[1]),
                "dense_s": t_dense,
                "naive_s": t_naive,
                "speedup": t_naive / t_dense,
                "max_abs_diff": err,
                "threads": threads,
            }
        )
    torch.set_num_threads(args.threads)
    _table(
        "Sliding windows on a 752x480 frame (naive: every window on its own crop; same run)",
        [
            "model",
            "threads",
            "windows",
            "dense s/frame",
            "dense fps",
            "naive s/frame",
            "speedup",
            "max |dense-naive|",
        ],
        [
            [
                r["model"],
                r["threads"],
                r["windows"],
                r["dense_s"],
                1 / r["dense_s"],
                r["naive_s"],
                r["speedup"],
                r["max_abs_diff"],
            ]
            for r in rows
        ],
    )
    if "bare_crop_s" in rows[0]:
        r = rows[0]
        print(
            f"FVGG on bare 100x100 crops (zero padding, not context: other numbers): {r['bare_crop_s']:.2f} "
            f"s/frame, dense is {r['speedup_vs_bare']:.1f}x faster"
        )
    return rows


# ---------------------------------------------------------------------------- simulated field data
def _look_rotation(look: np.ndarray, up_hint: np.ndarray) -> np.ndarray:
    """Head (FLU) axes in the world: x along `look`, y to the left, z up as far as `up_hint` allows."""
    x = look / np.linalg.norm(look)
    ref = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else up_hint
    y = np.cross(ref, x)
    y /= np.linalg.norm(y)
    return np.stack([x, y, np.cross(x, y)], axis=1)


def _targets(
    world, truth, rng: np.random.Generator, n: int
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(point, outward normal, a face direction) to look at: defects, distractors and plain concrete."""
    hosts = [f for f in world.faces if f.defect_host]

    def face_of(element: str, p: np.ndarray):
        cands = [f for f in hosts if f.element == element]
        return min(cands, key=lambda f: abs(float((p - f.origin) @ f.normal))) if cands else None

    defects = [(np.asarray(d.centroid_world), np.asarray(d.normal_world), d.element) for d in truth.defects]
    distract = [(np.asarray(d.centroid_world), None, d.element) for d in truth.distractors]
    out = []
    for _ in range(n):
        r = rng.random()
        if r < 0.5 and defects:
            p, nrm, el = defects[rng.integers(len(defects))]
            f = face_of(el, p)
        elif r < 0.7 and distract:
            p, nrm, el = distract[rng.integers(len(distract))]
            f = face_of(el, p)
            nrm = f.normal if f is not None else None
        else:
            f = hosts[rng.integers(len(hosts))]
            p = f.to_world(
                np.array(rng.uniform(0.1, f.size_u_m - 0.1)), np.array(rng.uniform(0.1, f.size_v_m - 0.1))
            )
            nrm = f.normal
        if f is None or nrm is None:
            continue
        out.append((np.asarray(p, float).reshape(3), np.asarray(nrm, float), np.asarray(f.e_u, float)))
    return out


def make_sim_logs(
    out_dir: Path, seeds: list[int], frames: int, standoff_m: tuple[float, float], threads: int = 2
) -> list[Path]:
    """Short simulated logs (cam0/cam1, depth0, label0) of views of defects, distractors and plain concrete
    of the world of each seed, for `dataset from-sim` (the renderer of sim/, posed directly)."""
    from flightlog import FlightLogWriter, ImuCalibration
    from sim.sensors import StereoRenderer
    from sim.world import BridgeWorld, WorldConfig

    logs = []
    for seed in seeds:
        log_dir = out_dir / f"views_seed{seed}"
        if (log_dir / "mav0" / "cam0" / "data.csv").is_file():
            logs.append(log_dir)
            continue
        world = BridgeWorld(WorldConfig.for_seed(seed))
        renderer = StereoRenderer(world, seed=seed, threads=threads)
        rng = np.random.default_rng([seed, 42])
        truth = world.defects_truth()
        t0 = 1_767_225_600_000_000_000 + seed * 10**12
        written = 0
        with FlightLogWriter(
            log_dir,
            renderer.calibrations,
            ImuCalibration(),
            meta={"simulator": "sim (posed views)", "seed": seed, "world": world.config.name},
        ) as w:
            w.write_defects(truth)
            for p, nrm, e_u in _targets(world, truth, rng, frames * 3):
                if written >= frames:
                    break
                d = float(rng.uniform(*standoff_m))
                lateral = rng.normal(0.0, 0.15 * d, 3)
                lateral -= (lateral @ nrm) * nrm
                cam = p + d * nrm + lateral
                if cam[2] < 0.4 or any(el.contains(cam[None], 0.2)[0] for el in world.elements):
                    continue
                look = p - cam + rng.normal(0.0, 0.05 * d, 3)
                t_hit, _ = world.cast(cam[None].astype(np.float32), (look / np.linalg.norm(look))[None])
                if not np.isfinite(t_hit[0]) or abs(float(t_hit[0]) - np.linalg.norm(look)) > 0.15 * d:
                    continue  # something else is in the way
                T = np.eye(4)
                T[:3, :3] = _look_rotation(look, e_u)
                T[:3, 3] = cam
                views = renderer.render(T)
                t = t0 + written * 50_000_000
                w.write_imu(t, np.zeros(3), np.array([0.0, 0.0, 9.81]))
                w.write_frame(
                    t,
                    {k: v.image for k, v in views.items()},
                    depth_m={"cam0": views["cam0"].depth_m},
                    labels={"cam0": views["cam0"].labels},
                )
                written += 1
        renderer.close()
        logs.append(log_dir)
        print(f"{log_dir}: {written} frames", flush=True)
    return logs


# ------------------------------------------------------------------------------ the demo model
def bench_demo_model(args, work: Path) -> dict:
    """The shipped compact model: trained on CSSC (FVGG soft targets with --teacher), fine-tuned on
    simulated field patches (the rule's cuts), then on the detector's own windows of the same worlds;
    each stage measured on the CSSC test split and the frames of a held-out simulated world (same run)."""
    from deepinspect.checkpoint import DEFAULT_MODEL
    from deepinspect.config import (
        BuildConfig,
        DetectConfig,
        FromSimConfig,
        ImportConfig,
        SimWindowsConfig,
        SplitConfig,
        TrainConfig,
        load_config,
    )
    from deepinspect.dataset_import import import_folders
    from deepinspect.detect import Detector
    from deepinspect.evaluate import evaluate
    from deepinspect.frame_eval import evaluate_frames
    from deepinspect.fromsim import build_from_sim
    from deepinspect.simwindows import build_window_set
    from deepinspect.split import split_manifest
    from deepinspect.train import train

    cssc = work / "cssc.csv"
    if not cssc.is_file():
        m = import_folders(CSSC, ImportConfig(verify_images=False)).manifest
        split_manifest(m, SplitConfig(seed=0)).write(cssc)
    logs = make_sim_logs(work / "simlogs", args.sim_seeds, args.sim_frames, (1.0, 3.5), args.threads)
    held_out = make_sim_logs(
        work / "simlogs", [args.sim_test_seed], args.sim_frames // 2, (1.0, 3.5), args.threads
    )
    # posed views are independent places: 1 s of frames per source; every frame, 80 cuts per size
    sim_cfg = FromSimConfig(
        segment_s=1.0, frame_step=1, build=BuildConfig(cuts_per_image=80, max_negatives_per_image=12)
    )
    sim_train = work / "sim_train" / "manifest.csv"
    if not sim_train.is_file():
        res = build_from_sim(logs, sim_train.parent, sim_cfg)
        split_manifest(res.manifest, SplitConfig(fractions=(0.85, 0.15, 0.0), seed=0)).write(sim_train)
    sim_test = work / "sim_test" / "manifest.csv"
    if not sim_test.is_file():
        build_from_sim(held_out, sim_test.parent, sim_cfg).manifest.write(sim_test)
    configs = REPO / "deepinspect" / "configs"
    stage1 = load_config(
        TrainConfig, configs / "compact_cssc.yaml", threads=args.threads, cache_dir=args.cache_dir
    )
    if args.teacher is not None:
        stage1 = stage1.model_copy(update={"teacher": Path(args.teacher)})
    cssc_only = work / "compact_cssc.pt"
    t0, c0 = time.time(), cpu_s()
    if not cssc_only.is_file():
        train([cssc], cssc_only, stage1)
    tuned = work / "compact_cssc_sim.pt"
    if not tuned.is_file():
        stage2 = load_config(
            TrainConfig, configs / "compact_sim_finetune.yaml", threads=args.threads, init_from=cssc_only
        )
        train([cssc, sim_train], tuned, stage2)
    # stage 3: the detector's own windows of the training worlds (plain concrete and background are
    # most of a flight's windows; the rule's random cuts have few and easy ones)
    window_logs = make_sim_logs(
        work / "simlogs", args.window_seeds, args.sim_frames, (1.0, 3.5), args.threads
    )
    windows = work / "sim_windows" / "manifest.csv"
    if not windows.is_file():
        res = build_window_set(window_logs, windows.parent, SimWindowsConfig())
        split_manifest(res.manifest, SplitConfig(fractions=(0.85, 0.15, 0.0), seed=0)).write(windows)
    shipped = work / "compact_sim_windows.pt"
    if not shipped.is_file():
        stage3 = load_config(
            TrainConfig, configs / "compact_sim_windows.yaml", threads=args.threads, init_from=tuned
        )
        train([cssc, windows], shipped, stage3)
    train_wall, train_cpu = time.time() - t0, cpu_s() - c0
    frame_sets = {f"views seed {args.sim_test_seed}": held_out}
    if args.flight_log is not None:
        frame_sets[f"flight {Path(args.flight_log).name}"] = [Path(args.flight_log)]
    rows = []
    models = (("CSSC only", cssc_only), ("CSSC + sim cuts", tuned), ("+ sim windows (shipped)", shipped))
    for name, path in models:
        row = {"model": name, "path": str(path)}
        m = evaluate(path, [cssc]).metrics
        row["cssc_test"] = {k: m[k] for k in ("accuracy", "mean_class_accuracy", "n")}
        m = evaluate(path, [sim_test]).metrics
        row["sim_patches"] = {k: m[k] for k in ("accuracy", "mean_class_accuracy", "n")}
        row["sim_patches"]["recall"] = {c: v["recall"] for c, v in m["per_class"].items()}
        for set_name, dirs in frame_sets.items():
            ev = evaluate_frames(
                Detector(path, DetectConfig(depth="groundtruth")), dirs, frame_step=args.frame_step
            )
            row[set_name] = {
                "accuracy": ev.metrics["accuracy"],
                "mean_class_accuracy": ev.metrics["mean_class_accuracy"],
                "recall": {c: v["recall"] for c, v in ev.metrics["per_class"].items()},
                "thresholded_mean_class_accuracy": ev.thresholded["mean_class_accuracy"],
                "frames": ev.frames,
                "windows": ev.metrics["n"],
            }
        rows.append(row)
        print(json.dumps(row), flush=True)
    header = ["model", "CSSC test acc / mean class", "sim patches acc / mean class / crack rec / spall rec"]
    header += [
        f"{k}: windows acc / mean class / crack rec / spall rec / thresholded mean class" for k in frame_sets
    ]
    table = []
    for r in rows:
        c, sp = r["cssc_test"], r["sim_patches"]
        line = [
            r["model"],
            f"{c['accuracy']:.3f} / {c['mean_class_accuracy']:.3f} ({c['n']} patches)",
            f"{sp['accuracy']:.3f} / {sp['mean_class_accuracy']:.3f} / {sp['recall']['crack']:.3f}"
            f" / {sp['recall']['spalling']:.3f} ({sp['n']} patches)",
        ]
        for k in frame_sets:
            f = r[k]
            line.append(
                f"{f['accuracy']:.3f} / {f['mean_class_accuracy']:.3f} / {f['recall']['crack']:.3f}"
                f" / {f['recall']['spalling']:.3f} / {f['thresholded_mean_class_accuracy']:.3f}"
                f" ({f['frames']} frames, {f['windows']} windows)"
            )
        table.append(line)
    _table(
        f"Compact model by stage (held-out worlds, same run; train {train_wall:.0f} s)",
        header,
        table,
    )
    if args.install:
        import shutil

        from deepinspect.checkpoint import record_metrics

        DEFAULT_MODEL.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(shipped, DEFAULT_MODEL)
        held_out_desc = {
            "sim_test_seed": args.sim_test_seed,
            "sim_train_seeds": list(args.sim_seeds),
            "frame_step": args.frame_step,
            "note": "CSSC test = source-photo test split; sim = a simulated world not trained on",
        }
        record_metrics(DEFAULT_MODEL, "held_out", {**held_out_desc, "models": rows})
        print(f"installed {shipped} as {DEFAULT_MODEL} (held-out metrics recorded in it)")
    return {"rows": rows, "train_wall_s": train_wall, "train_cpu_s": train_cpu}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", choices=["accuracy", "windows", "demo-model"], default=None)
    ap.add_argument("--inits", default="", help="comma list (default: every one available here)")
    ap.add_argument("--iterations", type=int, default=400)
    ap.add_argument("--variants", type=int, default=1, help="cached augmentation variants")
    ap.add_argument("--cap", type=int, default=None, help="max training patches per photo and class")
    ap.add_argument("--no-random-split", action="store_true")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--naive-windows", type=int, default=12)
    ap.add_argument("--cache-dir", type=Path, default=None)
    ap.add_argument("--work", type=Path, default=REPO / "runs" / "bench_deepinspect")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    ap.add_argument("--teacher", type=Path, default=None, help="FVGG for the demo model's soft targets")
    ap.add_argument("--sim-seeds", type=lambda s: [int(v) for v in s.split(",")], default=[1, 2, 3, 4])
    ap.add_argument("--sim-test-seed", type=int, default=5)
    ap.add_argument(
        "--window-seeds",
        type=lambda s: [int(v) for v in s.split(",")],
        default=[1, 2, 3, 4, 6, 7, 8, 9, 10, 11, 12, 13],
        help="worlds whose views give the detector-window set (stage 3)",
    )
    ap.add_argument("--sim-frames", type=int, default=120, help="rendered views per world")
    ap.add_argument("--install", action="store_true", help="copy the tuned model to deepinspect/assets/")
    ap.add_argument("--flight-log", type=Path, default=None, help="a flown simulated log to evaluate on too")
    ap.add_argument("--frame-step", type=int, default=2, help="every n-th frame of the held-out logs")
    args = ap.parse_args()
    os.environ.setdefault("DEEPINSPECT_QUIET", "1")
    args.work.mkdir(parents=True, exist_ok=True)
    results: dict = {}
    if args.only in (None, "windows"):
        results["windows"] = bench_windows(args)
    if args.only in (None, "accuracy"):
        if not CSSC.is_dir():
            print(f"skipping accuracy: {CSSC} not present")
        else:
            results["accuracy"] = bench_accuracy(args, args.work)
    if args.only == "demo-model":
        results["demo_model"] = bench_demo_model(args, args.work)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
