"""Deep-Inspector commands: `bridgescan dataset import|build|from-sim|split|stats|sheet`,
`bridgescan train`, `bridgescan evaluate`, `bridgescan detect`. Heavy imports stay inside the commands."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

dataset_app = typer.Typer(
    help="CSSC-style data sets: import, build by the paper's rule, from-sim, split, stats, contact sheets.",
    no_args_is_help=True,
)


def _fail(exc: Exception) -> None:
    typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
    raise typer.Exit(1)


def _print_skipped(skipped: list, out: Path) -> None:
    if not skipped:
        return
    path = out.with_name(out.stem + ".skipped.csv")
    with path.open("w") as f:
        f.write("path,reason\n")
        for p, reason in skipped:
            f.write(f"{p},{str(reason).replace(',', ';')}\n")
    typer.echo(f"skipped {len(skipped)} file(s), listed in {path}")
    for p, reason in skipped[:5]:
        typer.echo(f"  {p}: {reason}")


@dataset_app.command("import")
def dataset_import(
    root: Annotated[Path, typer.Argument(help="folder with one sub-folder per class (CSSC patches100)")],
    out: Annotated[Path, typer.Option("--out", "-o", help="manifest CSV to write")],
    config: Annotated[Path | None, typer.Option(help="ImportConfig YAML")] = None,
    mismatched_prefix: Annotated[
        str | None, typer.Option(help="keep|drop names whose prefix disagrees")
    ] = None,
    unnumbered_block: Annotated[int | None, typer.Option(help="five-digit names per pseudo-source")] = None,
    verify: Annotated[bool, typer.Option(help="decode every image to find corrupt ones")] = True,
) -> None:
    """Import a folder-per-class patch set into a manifest (path, class, source photo, size)."""
    from deepinspect.config import ImportConfig, load_config
    from deepinspect.dataset_import import import_folders

    try:
        cfg = load_config(
            ImportConfig,
            config,
            mismatched_prefix=mismatched_prefix,
            unnumbered_block=unnumbered_block,
            verify_images=verify,
        )
        res = import_folders(root, cfg)
    except ValueError as exc:
        _fail(exc)
    res.manifest.write(out)
    typer.echo(
        f"{out}: {len(res.manifest)} patches, {len(res.manifest.sources())} sources, "
        f"{dict(res.manifest.counts())}"
    )
    for note, n in sorted(res.notes.items()):
        typer.echo(f"  names read as {note}: {n}")
    _print_skipped(res.skipped, out)


@dataset_app.command("build")
def dataset_build(
    out: Annotated[Path, typer.Option("--out", "-o", help="folder for the sub-images and manifest.csv")],
    images: Annotated[Path | None, typer.Option(help="folder of full images (with --masks)")] = None,
    masks: Annotated[
        Path | None, typer.Option(help="masks: <class>/<stem>.png or class-id <stem>.png")
    ] = None,
    labelme: Annotated[Path | None, typer.Option(help="folder of LabelMe JSON files")] = None,
    coco: Annotated[Path | None, typer.Option(help="COCO instances JSON")] = None,
    coco_images: Annotated[Path | None, typer.Option(help="image folder of the COCO file")] = None,
    config: Annotated[Path | None, typer.Option(help="BuildConfig YAML")] = None,
    seed: Annotated[int | None, typer.Option()] = None,
) -> None:
    """Sub-images of 100x100 and 130x130 from labelled images by the paper's pixel rule."""
    from deepinspect import labels
    from deepinspect.build import build_subimages
    from deepinspect.config import BuildConfig, load_config

    try:
        cfg = load_config(BuildConfig, config, seed=seed)
        if images is not None and masks is not None:
            items = list(labels.png_masks(images, masks))
        elif labelme is not None:
            items = list(labels.labelme_folder(labelme))
        elif coco is not None:
            items = list(labels.coco(coco, coco_images))
        else:
            raise ValueError("give --images and --masks, or --labelme, or --coco")
        if not items:
            raise ValueError("no labelled images found")
        res = build_subimages(items, out, cfg, total=len(items))
        res.manifest.check_classes(out)
    except ValueError as exc:
        _fail(exc)
    path = res.manifest.write(out / "manifest.csv")
    typer.echo(f"{path}: {len(res.manifest)} sub-images {dict(res.manifest.counts())}; cuts {res.counts}")
    _print_skipped(res.skipped, path)


@dataset_app.command("from-sim")
def dataset_from_sim(
    logs: Annotated[list[Path], typer.Argument(help="simulated flight logs (with mav0/label0)")],
    out: Annotated[Path, typer.Option("--out", "-o", help="folder for the sub-images and manifest.csv")],
    config: Annotated[
        Path | None, typer.Option(help="FromSimConfig (or, with --windows, SimWindowsConfig) YAML")
    ] = None,
    frame_step: Annotated[int | None, typer.Option(help="use every n-th frame")] = None,
    windows: Annotated[
        bool, typer.Option("--windows", help="the detector's own windows instead of the rule's random cuts")
    ] = False,
    hard_negatives: Annotated[
        Path | None,
        typer.Option(help="with --windows: also keep the plain windows this model calls a defect"),
    ] = None,
) -> None:
    """Field data from simulated logs and their ground-truth label images, by the paper's rule
    (random cuts), or as the detector's windows (--windows)."""
    from deepinspect.config import FromSimConfig, SimWindowsConfig, load_config
    from deepinspect.fromsim import build_from_sim
    from deepinspect.simwindows import build_window_set
    from flightlog import LogError

    try:
        if hard_negatives is not None and not windows:
            raise ValueError("--hard-negatives needs --windows")
        if windows:
            overrides = {"frame_step": frame_step, "hard_negative_model": hard_negatives}
            res = build_window_set(list(logs), out, load_config(SimWindowsConfig, config, **overrides))
        else:
            res = build_from_sim(list(logs), out, load_config(FromSimConfig, config, frame_step=frame_step))
        res.manifest.check_classes(out)
    except (ValueError, LogError) as exc:
        _fail(exc)
    path = res.manifest.write(out / "manifest.csv")
    what = "windows" if windows else "cuts"
    typer.echo(f"{path}: {len(res.manifest)} sub-images {dict(res.manifest.counts())}; {what} {res.counts}")
    _print_skipped(res.skipped, path)


@dataset_app.command("split")
def dataset_split(
    manifest: Annotated[Path, typer.Argument(help="manifest CSV")],
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="manifest with a split column (default: in place)")
    ] = None,
    by: Annotated[str, typer.Option(help="source (photo) or file (random, paper-style)")] = "source",
    seed: Annotated[int, typer.Option()] = 0,
    fractions: Annotated[str, typer.Option(help="train,val,test")] = "0.7,0.1,0.2",
) -> None:
    """Split 70/10/20 by source photo (no photo on two sides), seeded."""
    from deepinspect.config import SplitConfig
    from deepinspect.manifest import Manifest
    from deepinspect.split import sources_on_several_sides, split_manifest, split_summary

    try:
        fr = tuple(float(v) for v in fractions.split(","))
        m = split_manifest(Manifest.read(manifest), SplitConfig(fractions=fr, seed=seed, by=by))
    except ValueError as exc:
        _fail(exc)
    path = m.write(out or manifest)
    typer.echo(f"{path}: split by {by}, seed {seed}")
    for sp, row in split_summary(m).items():
        typer.echo(f"  {sp:5s} {row}")
    if by == "source" and sources_on_several_sides(m):
        _fail(RuntimeError("a source lies on two sides"))


@dataset_app.command("stats")
def dataset_stats_cmd(
    manifest: Annotated[Path, typer.Argument(help="manifest CSV")],
    as_json: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
) -> None:
    """Counts per class, split and source; image sizes; how deviating names were read."""
    from rich.console import Console
    from rich.table import Table

    from deepinspect.manifest import Manifest
    from deepinspect.stats import dataset_stats

    try:
        st = dataset_stats(Manifest.read(manifest))
    except ValueError as exc:
        _fail(exc)
    if as_json:
        typer.echo(json.dumps(st, indent=1))
        return
    t = Table(title=f"{manifest}: {st['n']} patches, {st['sources']} sources {st['sources_by_family']}")
    for col in ("class", "patches", "sources", "per source min/median/max"):
        t.add_column(col)
    for c, n in st["classes"].items():
        pps = st["patches_per_source"][c]
        t.add_row(
            c, str(n), str(st["sources_per_class"][c]), f"{pps['min']} / {pps['median']:g} / {pps['max']}"
        )
    console = Console()
    console.print(t)
    console.print(f"splits: {st['splits']}")
    console.print(f"sizes: {st['sizes']}")
    if st["notes"]:
        console.print(f"name notes: {st['notes']}")


@dataset_app.command("sheet")
def dataset_sheet(
    manifest: Annotated[Path, typer.Argument(help="manifest CSV")],
    out: Annotated[Path, typer.Option("--out", "-o", help="folder for sheet_<class>.png")],
    per_class: Annotated[int, typer.Option(help="patches per sheet")] = 64,
    seed: Annotated[int, typer.Option()] = 0,
) -> None:
    """A contact sheet PNG per class."""
    from deepinspect.manifest import Manifest
    from deepinspect.stats import contact_sheets

    try:
        paths = contact_sheets(Manifest.read(manifest), out, per_class=per_class, seed=seed)
    except ValueError as exc:
        _fail(exc)
    for p in paths:
        typer.echo(str(p))


def train_cmd(
    data: Annotated[list[Path], typer.Option("--data", "-d", help="manifest CSV (repeat to combine)")],
    out: Annotated[Path, typer.Option("--out", "-o", help="model file to write")],
    config: Annotated[Path | None, typer.Option(help="TrainConfig YAML")] = None,
    arch: Annotated[str | None, typer.Option(help="fvgg | compact")] = None,
    init: Annotated[str | None, typer.Option(help="auto | imagenet | hed | scratch")] = None,
    iterations: Annotated[int | None, typer.Option()] = None,
    batch_size: Annotated[int | None, typer.Option()] = None,
    lr: Annotated[float | None, typer.Option()] = None,
    seed: Annotated[int | None, typer.Option()] = None,
    split_by: Annotated[
        str | None, typer.Option(help="re-split by source or file (random, paper-style)")
    ] = None,
    teacher: Annotated[
        Path | None, typer.Option(help="FVGG model whose soft targets the compact model learns")
    ] = None,
    init_from: Annotated[Path | None, typer.Option(help="model file to fine-tune")] = None,
    cache_dir: Annotated[Path | None, typer.Option(help="trunk feature cache folder")] = None,
    resume: Annotated[bool, typer.Option(help="continue from <out>.resume.pt")] = True,
) -> None:
    """Train FVGG (default: the paper's 400 x 40 schedule) or the compact model; writes a model file."""
    from deepinspect.config import TrainConfig, load_config
    from deepinspect.train import train

    try:
        cfg = load_config(
            TrainConfig,
            config,
            arch=arch,
            init=init,
            iterations=iterations,
            batch_size=batch_size,
            lr=lr,
            seed=seed,
            teacher=teacher,
            init_from=init_from,
            cache_dir=cache_dir,
        )
        if split_by is not None:
            cfg = cfg.model_copy(update={"split": cfg.split.model_copy(update={"by": split_by})})
        _, info = train(data, out, cfg, resplit=split_by is not None, resume=resume)
    except (ValueError, FileNotFoundError) as exc:
        _fail(exc)
    test = info.metrics.get("test")
    scores = (
        f"test accuracy {test['accuracy']:.2%}, mean class accuracy {test['mean_class_accuracy']:.2%}"
        if test
        else "no test split (evaluate it with `bridgescan evaluate`)"
    )
    typer.echo(f"{out}: {info.arch}, {scores}, thresholds {info.thresholds}")


def evaluate_cmd(
    model: Annotated[Path, typer.Option("--model", "-m", help="model file")],
    data: Annotated[list[Path], typer.Option("--data", "-d", help="manifest CSV")],
    as_json: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
    confusion: Annotated[
        Path | None, typer.Option(help="confusion matrix PNG (default: <model>.confusion.png)")
    ] = None,
    precision: Annotated[str, typer.Option(help="fp32 | bf16 (FVGG trunk)")] = "fp32",
) -> None:
    """Accuracy, per-class precision/recall/F1 and the confusion matrix on the model's test split."""
    from deepinspect.evaluate import evaluate

    try:
        ev = evaluate(model, data, confusion or model.with_suffix(".confusion.png"), precision=precision)
    except (ValueError, FileNotFoundError) as exc:
        _fail(exc)
    if as_json:
        typer.echo(json.dumps(ev.to_dict(), indent=1))
        return
    m = ev.metrics
    typer.echo(f"{model} on {m['n']} test patches ({ev.split}; {ev.excluded} excluded)")
    typer.echo(f"  accuracy {m['accuracy']:.2%}, mean class accuracy {m['mean_class_accuracy']:.2%}")
    for c, row in m["per_class"].items():
        typer.echo(
            f"  {c:10s} precision {row['precision']:.3f} recall {row['recall']:.3f} f1 {row['f1']:.3f} "
            f"(n={row['support']})"
        )
    typer.echo(f"  with the calibrated thresholds: accuracy {ev.thresholded['accuracy']:.2%}")
    typer.echo(f"  confusion matrix: {ev.confusion_png}")


def detect_cmd(
    log_dir: Annotated[Path, typer.Argument(help="flight log folder (EuRoC/ASL)")],
    out: Annotated[Path, typer.Option("--out", "-o", help="detections JSON lines")],
    model: Annotated[
        Path | None, typer.Option("--model", "-m", help="model file (default: the shipped one)")
    ] = None,
    overlay: Annotated[Path | None, typer.Option(help="overlay PNG folder, or a .mp4/.avi video")] = None,
    config: Annotated[Path | None, typer.Option(help="DetectConfig YAML")] = None,
    depth: Annotated[str | None, typer.Option(help="auto | groundtruth | stereo | standoff")] = None,
    standoff_m: Annotated[float | None, typer.Option(help="distance when no depth is known")] = None,
    window_m: Annotated[float | None, typer.Option(help="window size on the surface")] = None,
    frame_step: Annotated[int | None, typer.Option(help="every n-th frame")] = None,
    camera: Annotated[str | None, typer.Option()] = None,
) -> None:
    """Dense sliding-window detection over a log -> detections.jsonl (format of docs/interfaces.md)."""
    import logging

    from deepinspect.config import DetectConfig, load_config
    from deepinspect.detect import detect_log
    from flightlog import LogError

    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        cfg = load_config(
            DetectConfig,
            config,
            depth=depth,
            standoff_m=standoff_m,
            window_m=window_m,
            frame_step=frame_step,
            camera=camera,
        )
        summary = detect_log(log_dir, out, model, cfg, overlay)
    except (ValueError, LogError, FileNotFoundError) as exc:
        _fail(exc)
    typer.echo(f"model: {summary.model}")
    typer.echo(
        f"{out}: {summary.frames} frames, {summary.windows} windows, defect windows "
        f"{summary.defect_windows}, depth from {summary.depth_mode}"
    )
    if summary.overlay:
        typer.echo(f"overlay: {summary.overlay}")
    for s in summary.skipped[:5]:
        typer.echo(f"  skipped: {s}")


def register(app: typer.Typer) -> None:
    """Add this stage's commands to `app`."""
    app.add_typer(dataset_app, name="dataset")
    app.command("train")(train_cmd)
    app.command("evaluate")(evaluate_cmd)
    app.command("detect")(detect_cmd)
