"""Model files: the network's weights with everything needed to trust and reuse them (architecture,
classes, input size and convention, initial weights, data manifest hash, split, thresholds, metrics).

`load_model(None)` loads the compact model shipped in the package (`DEFAULT_MODEL`) and says so.
"""

from __future__ import annotations

import datetime as dt
import logging
from dataclasses import dataclass, field
from pathlib import Path

import torch

from deepinspect.compact import CompactNet, CompactSpec
from deepinspect.model import FVGG
from deepinspect.weights import CONVENTIONS

FORMAT = "deepinspect-model/1"
DEFAULT_MODEL = Path(__file__).resolve().parent / "assets" / "compact_cssc_sim.pt"
log = logging.getLogger("deepinspect")


class ModelFileError(ValueError):
    def __init__(self, path: Path | str, message: str):
        self.path = Path(path)
        super().__init__(f"{self.path}: {message}")


@dataclass
class ModelInfo:
    """What a model file says about its network."""

    arch: str
    classes: tuple[str, ...]
    input_size: int  # window side in pixels at the network's scale
    path: Path | None = None
    thresholds: dict[str, float] = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)  # init, manifest hash, split, config, history, ...

    def describe(self) -> str:
        acc = self.metrics.get("test", {}).get("accuracy")
        acc_s = f", test accuracy {acc:.1%}" if isinstance(acc, float) else ""
        return f"{self.arch} model {self.path} ({self.input_size} px windows{acc_s})"


def save_model(path: Path | str, model: FVGG | CompactNet, info: ModelInfo, half: bool = True) -> Path:
    """Write atomically; floating tensors in float16 when `half` (FVGG: 270 MB instead of 540 MB)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    frozen = _frozen_names(model)  # kept exact: they are the initial weights (and key the feature cache)
    sd = {
        k: (
            v.half() if half and v.is_floating_point() and v.numel() > 4096 and k not in frozen else v.clone()
        )
        for k, v in model.state_dict().items()
    }
    payload = {
        "format": FORMAT,
        "arch": info.arch,
        "classes": list(info.classes),
        "input_size": int(info.input_size),
        "thresholds": dict(info.thresholds),
        "metrics": info.metrics,
        "meta": {**info.meta, "saved": dt.datetime.now(dt.UTC).isoformat(timespec="seconds")},
        "state_dict": sd,
    }
    if isinstance(model, FVGG):
        payload["fvgg"] = {
            "frozen_layers": model.frozen_layers,
            "convention": model.norm.convention_name,
            "n_classes": model.n_classes,
        }
    else:
        payload["compact"] = model.spec.model_dump()
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)
    return path


def _frozen_names(model: FVGG | CompactNet) -> set[str]:
    if not isinstance(model, FVGG):
        return set()
    return {n for n, p in model.named_parameters() if not p.requires_grad}


def load_model(path: Path | str | None = None) -> tuple[FVGG | CompactNet, ModelInfo]:
    """A model in eval mode and its info; None loads the shipped compact model (logged)."""
    if path is None:
        path = DEFAULT_MODEL
        if not path.is_file():
            raise ModelFileError(
                path, "the shipped default model is missing (train one with `bridgescan train`)"
            )
        log.info("no model given: using the shipped default %s", path)
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(path, "model file not found")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for bad files
        raise ModelFileError(path, f"not a readable model file ({type(exc).__name__}: {exc})") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ModelFileError(path, f"not a {FORMAT} file")
    try:
        arch = payload["arch"]
        if arch == "fvgg":
            f = payload["fvgg"]
            model: FVGG | CompactNet = FVGG(f["n_classes"], f["frozen_layers"], CONVENTIONS[f["convention"]])
        elif arch == "compact":
            model = CompactNet(CompactSpec.model_validate(payload["compact"]))
        else:
            raise ModelFileError(path, f"unknown architecture '{arch}'")
        sd = {k: v.float() if v.is_floating_point() else v for k, v in payload["state_dict"].items()}
        model.load_state_dict(sd)
    except (KeyError, RuntimeError, ValueError) as exc:
        raise ModelFileError(
            path, f"model file is incomplete or does not match its architecture: {exc}"
        ) from exc
    model.input_size = int(payload["input_size"])
    info = ModelInfo(
        arch,
        tuple(payload["classes"]),
        int(payload["input_size"]),
        path,
        dict(payload.get("thresholds", {})),
        payload.get("metrics", {}),
        payload.get("meta", {}),
    )
    return model.eval(), info


def record_metrics(path: Path | str, name: str, metrics: dict) -> None:
    """Add (or replace) `metrics[name]` in a model file, e.g. results measured after training on
    held-out data; written atomically, weights untouched."""
    path = Path(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for bad files
        raise ModelFileError(path, f"not a readable model file ({type(exc).__name__}: {exc})") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ModelFileError(path, f"not a {FORMAT} file")
    payload.setdefault("metrics", {})[name] = metrics
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)
