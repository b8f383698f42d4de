"""Classification metrics (accuracy, mean per-class accuracy, precision/recall/F1, confusion matrix),
per-class thresholds, and the confusion-matrix plot."""

from __future__ import annotations

from pathlib import Path

import numpy as np

DEFAULT_THRESHOLD = 0.5


def decide(probs: np.ndarray, classes: tuple[str, ...], thresholds: dict[str, float] | None) -> np.ndarray:
    """Class ids from probabilities (N, C): the most probable defect class whose probability reaches its
    threshold, else class 0 (no_defect). Without thresholds: argmax."""
    probs = np.asarray(probs)
    if thresholds is None:
        return probs.argmax(axis=1)
    thr = np.array([np.inf] + [thresholds.get(c, DEFAULT_THRESHOLD) for c in classes[1:]])
    passing = np.where(probs >= thr[None, :], probs, -1.0)
    passing[:, 0] = -0.5  # no_defect wins only when no defect class passes
    best = passing.argmax(axis=1)
    return np.where(passing.max(axis=1) >= 0.0, best, 0)


def classification_metrics(y_true: np.ndarray, y_pred: np.ndarray, classes: tuple[str, ...]) -> dict:
    from sklearn.metrics import confusion_matrix, precision_recall_fscore_support

    y_true, y_pred = np.asarray(y_true), np.asarray(y_pred)
    labels = list(range(len(classes)))
    cm = confusion_matrix(y_true, y_pred, labels=labels)
    p, r, f, support = precision_recall_fscore_support(y_true, y_pred, labels=labels, zero_division=0)
    per_class = {
        c: {"precision": float(p[i]), "recall": float(r[i]), "f1": float(f[i]), "support": int(support[i])}
        for i, c in enumerate(classes)
    }
    present = support > 0
    return {
        "n": len(y_true),
        "accuracy": float((y_true == y_pred).mean()) if len(y_true) else float("nan"),
        "mean_class_accuracy": float(r[present].mean()) if present.any() else float("nan"),
        "per_class": per_class,
        "confusion": cm.tolist(),  # rows: true class, columns: predicted
        "classes": list(classes),
    }


def calibrate_thresholds(
    probs: np.ndarray, y_true: np.ndarray, classes: tuple[str, ...], grid: np.ndarray | None = None
) -> dict[str, float]:
    """Per defect class, the threshold on its probability that maximises its F1 (one class vs the rest)."""
    grid = np.round(np.arange(0.05, 0.96, 0.05), 2) if grid is None else grid
    out = {}
    for c_id, c in enumerate(classes):
        if c_id == 0:
            continue
        pos = y_true == c_id
        if not pos.any():
            out[c] = DEFAULT_THRESHOLD
            continue
        best, best_t = -1.0, DEFAULT_THRESHOLD
        for t in grid:
            pred = probs[:, c_id] >= t
            tp = float((pred & pos).sum())
            f1 = 2 * tp / max(1.0, float(pred.sum() + pos.sum()))
            if f1 > best + 1e-9:
                best, best_t = f1, float(t)
        out[c] = best_t
    return out


def plot_confusion(metrics: dict, path: Path | str, title: str = "") -> Path:
    """The confusion matrix as a PNG (counts and row-normalised recall)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cm = np.asarray(metrics["confusion"], dtype=float)
    classes = metrics["classes"]
    norm = cm / np.maximum(cm.sum(axis=1, keepdims=True), 1.0)
    fig, ax = plt.subplots(figsize=(4.8, 4.2), dpi=120)
    ax.imshow(norm, cmap="Blues", vmin=0.0, vmax=1.0)
    for i in range(len(classes)):
        for j in range(len(classes)):
            ax.text(
                j,
                i,
                f"{int(cm[i, j])}\n{norm[i, j]:.1%}",
                ha="center",
                va="center",
                color="white" if norm[i, j] > 0.5 else "black",
                fontsize=8,
            )
    ax.set_xticks(range(len(classes)), classes, rotation=20)
    ax.set_yticks(range(len(classes)), classes)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    acc = metrics.get("accuracy", float("nan"))
    mca = metrics.get("mean_class_accuracy", float("nan"))
    ax.set_title(f"{title}\naccuracy {acc:.2%}, mean class accuracy {mca:.2%}".strip(), fontsize=9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
