"""Deep-Inspector: CSSC dataset tools, the FVGG classifier, dense sliding windows, multi-view votes.

Data:      import_folders, build_subimages, build_from_sim, split_manifest, Manifest
Models:    FVGG (VGG-16, first 11 weight layers frozen), CompactNet (the shipped demo model), load_model
Training:  train, evaluate
Inference: DenseClassifier (trunk once per frame, fully connected layers as convolutions),
           Detector / detect_log (distance-dependent window), MultiViewVote, decide (per-class thresholds)
Files:     DetectionsWriter / read_detections (JSON lines of docs/interfaces.md)
"""

from deepinspect.build import build_subimages, rule_label
from deepinspect.checkpoint import DEFAULT_MODEL, ModelInfo, load_model, save_model
from deepinspect.compact import CompactNet, CompactSpec
from deepinspect.config import (
    AugmentConfig,
    BuildConfig,
    DetectConfig,
    FromSimConfig,
    ImportConfig,
    SplitConfig,
    TrainConfig,
    load_config,
)
from deepinspect.dataset_import import import_folders
from deepinspect.dense import DenseClassifier
from deepinspect.detect import Detector, detect_log
from deepinspect.detections import DetectionsWriter, FrameDetections, Window, read_detections
from deepinspect.evaluate import evaluate
from deepinspect.fromsim import build_from_sim
from deepinspect.manifest import Manifest, Sample
from deepinspect.metrics import decide
from deepinspect.model import FVGG
from deepinspect.split import split_manifest
from deepinspect.train import train
from deepinspect.vote import MultiViewVote, image_vote

__all__ = [
    "DEFAULT_MODEL",
    "FVGG",
    "AugmentConfig",
    "BuildConfig",
    "CompactNet",
    "CompactSpec",
    "DenseClassifier",
    "DetectConfig",
    "DetectionsWriter",
    "Detector",
    "FrameDetections",
    "FromSimConfig",
    "ImportConfig",
    "Manifest",
    "ModelInfo",
    "MultiViewVote",
    "Sample",
    "SplitConfig",
    "TrainConfig",
    "Window",
    "build_from_sim",
    "build_subimages",
    "decide",
    "detect_log",
    "evaluate",
    "image_vote",
    "import_folders",
    "load_config",
    "load_model",
    "read_detections",
    "rule_label",
    "save_model",
    "split_manifest",
    "train",
]
