"""`bridgescan slam` (loop closing and pose graph over a flight log and its VIO trajectory) and
`bridgescan vocab train` (the ORB bag-of-words vocabulary)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

vocab_app = typer.Typer(
    help="ORB bag-of-visual-words vocabulary for place recognition.", no_args_is_help=True
)


def register(app: typer.Typer) -> None:
    """Add this stage's commands to `app`."""
    app.command("slam")(slam_command)
    app.add_typer(vocab_app, name="vocab")


def _progress(total: int, what: str):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    bar = Progress(TextColumn(what), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(), transient=True)
    task = bar.add_task(what, total=total)
    return bar, lambda done, *_: bar.update(task, completed=done + 1)


def slam_command(
    logdir: Annotated[Path, typer.Argument(help="flight log folder (EuRoC/ASL layout, holding mav0)")],
    vio: Annotated[Path, typer.Option("--vio", help="VIO trajectory (TUM); its .vio.npz beside it is used")],
    out: Annotated[Path, typer.Option("--out", "-o", help="corrected trajectory (TUM) to write")] = Path(
        "traj_slam.tum"
    ),
    vocab: Annotated[Path | None, typer.Option(help="vocabulary .npz (default: the shipped one)")] = None,
    config: Annotated[
        Path | None, typer.Option(help="SLAM config YAML (slam.SlamConfig; partial is fine)")
    ] = None,
    plot: Annotated[
        bool, typer.Option(help="write OUT's stem + .png: VIO and corrected paths, loops")
    ] = True,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no progress bar or summary")] = False,
) -> None:
    """Close loops over LOGDIR on top of the VIO trajectory and optimise the pose graph (GTSAM).

    Writes OUT (full-rate corrected trajectory, TUM), OUT's stem + `.keyframes.tum`
    (optimised key frames), `.g2o` (the pose graph), `.loops.json` (loops and counts) and `.png` (a plot)."""
    import contextlib

    from flightlog import FlightLog, LogError, read_tum
    from slam import SlamConfig, Vocabulary, load_vio_states, max_correction, run_log, write_outputs

    try:
        cfg = SlamConfig.from_yaml(config) if config else SlamConfig()
        vocabulary = Vocabulary.load(vocab) if vocab else Vocabulary.default()
        log = FlightLog.open(logdir)
        traj = read_tum(vio)
        states = load_vio_states(vio.with_name(vio.stem + ".vio.npz"), traj)
        bar, on_frame = _progress(len(traj), "slam") if not quiet else (contextlib.nullcontext(), None)
        with bar:
            result, slam = run_log(
                log, traj, vio_states=states, vocabulary=vocabulary, cfg=cfg, on_frame=on_frame
            )
    except (LogError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from exc
    paths = write_outputs(result, slam, out)
    if plot:
        from slam.plot import plot_trajectories

        kf = result.keyframes_optimised.p_world_body
        loops = [(kf[m.old_id], kf[m.query_id]) for m in result.accepted]
        paths["plot"] = plot_trajectories(
            {"VIO": traj, "SLAM": result.corrected}, out.with_suffix(".png"), loops, title=str(logdir)
        )
    if quiet:
        return
    from rich.console import Console

    con = Console()
    c = result.counts
    dt, dr = max_correction(result)
    con.print(
        f"[bold]{len(result.keyframe_t_ns)}[/] key frames; loops: {c.proposed} proposed, "
        f"{c.verified} verified, "
        f"{c.confirmed} confirmed, [bold]{len(result.accepted)}[/] accepted; largest correction "
        f"{dt:.3f} m / {dr * 57.2958:.2f} deg; covariances from {'the VIO' if states else 'the drift model'}"
    )
    if result.fixes is not None:
        f = result.fixes
        con.print(
            f"telemetry fixes (RTK) on {f.n_fixes} key frames: {f.prefit_horizontal_m:.3f} m horizontal, "
            f"{f.prefit_vertical_m:.3f} m vertical from the loop-closed path before, "
            f"{f.residual_horizontal_m:.3f} / {f.residual_vertical_m:.3f} m after"
        )
    ms = result.timings.mean()
    con.print("ms per key frame: " + ", ".join(f"{k.removesuffix('_ms')} {v:.1f}" for k, v in ms.items()))
    for name, path in paths.items():
        con.print(f"{name}: {path}")


@vocab_app.command("train")
def vocab_train_command(
    logdirs: Annotated[list[Path], typer.Argument(help="flight logs whose images train the vocabulary")],
    out: Annotated[Path, typer.Option("--out", "-o", help="vocabulary file (.npz) to write")] = Path(
        "vocab.npz"
    ),
    words: Annotated[int, typer.Option(help="number of visual words")] = 1000,
    frame_step: Annotated[int, typer.Option(help="use every n-th frame of each camera")] = 5,
    config: Annotated[Path | None, typer.Option(help="SLAM config YAML (ORB settings)")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q")] = False,
) -> None:
    """Train an ORB vocabulary (k-majority words, TF-IDF weights) on the images of LOGDIRS."""
    import contextlib

    from flightlog import LogError
    from slam import SlamConfig, train_vocabulary, training_images
    from slam.features import OrbExtractor
    from slam.runner import count_training_images

    try:
        cfg = SlamConfig.from_yaml(config) if config else SlamConfig()
        vcfg = cfg.vocabulary.model_copy(update={"n_words": words, "frame_step": frame_step})
        orb = OrbExtractor(cfg.features)
        total = count_training_images(list(logdirs), vcfg.frame_step)
        bar, progress = _progress(total, "ORB") if not quiet else (contextlib.nullcontext(), None)
        with bar:
            vocabulary = train_vocabulary(
                training_images(list(logdirs), vcfg.frame_step),
                lambda img: orb.detect(img)[1],
                vcfg,
                sources=[str(p) for p in logdirs],
                progress=(lambda k: progress(k - 1)) if progress else None,
            )
    except (LogError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from exc
    vocabulary.save(out)
    if not quiet:
        typer.echo(f"{len(vocabulary)} words from {vocabulary.n_training_images} images -> {out}")
