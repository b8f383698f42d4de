"""Top and side views of trajectories (matplotlib PNG), with the accepted loops drawn between key frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flightlog import Trajectory

_STYLES = {"ground truth": ("k-", 1.5), "VIO": ("r-", 0.8), "SLAM": ("b-", 0.8)}


def plot_trajectories(
    trajectories: dict[str, Trajectory],
    path: Path | str,
    loops_xyz: list[tuple[np.ndarray, np.ndarray]] | None = None,
    title: str = "",
) -> Path:
    """Write a PNG with a top view (x, y) and a side view (the longer horizontal axis against z).

    loops_xyz: (p_old, p_query) world positions of loop key frames, drawn as thin green lines.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    allp = np.concatenate([t.p_world_body for t in trajectories.values() if len(t)])
    extent = np.ptp(allp, axis=0)
    horizontal = int(np.argmax(extent[:2]))
    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    views = ((0, 1, "top view (x, y) [m]"), (horizontal, 2, f"side view ({'xy'[horizontal]}, z) [m]"))
    for ax, (a, b, name) in zip(axes, views, strict=True):
        for label, traj in trajectories.items():
            style, lw = _STYLES.get(label, ("-", 1.0))
            ax.plot(traj.p_world_body[:, a], traj.p_world_body[:, b], style, lw=lw, label=label)
        for p_old, p_query in loops_xyz or []:
            ax.plot([p_old[a], p_query[a]], [p_old[b], p_query[b]], "g-", lw=0.4, alpha=0.6)
        ax.set_title(name)
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(loc="best")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
