"""The compact window classifier shipped for the demo: a small all-convolution network without
padding whose receptive field is exactly its window (64 px), so a window's probabilities depend on
the window's pixels only and the dense pass over a frame equals classifying every crop.

It reads luminance (mono cameras; RGB input is converted inside), ~160k parameters (0.6 MB), about
5 kFLOP per input pixel: a 752x480 frame costs ~1.8 GFLOP. Trained on CSSC patches (resized to the
window; soft targets from an FVGG teacher optional, the shipped model has none), then fine-tuned on
simulated field patches (`dataset from-sim`); deepinspect/configs/compact_*.yaml hold both stages.
"""

from __future__ import annotations

import torch
import torch.nn as nn
from pydantic import BaseModel, ConfigDict

LUMA = (0.299, 0.587, 0.114)


class CompactSpec(BaseModel):
    """Layers as (kernel, stride, out channels); the last layer maps to the classes with a 1x1 conv."""

    model_config = ConfigDict(extra="forbid")
    window_px: int = 64
    layers: list[tuple[int, int, int]] = [
        (4, 2, 16),
        (3, 2, 32),
        (3, 1, 48),
        (3, 2, 64),
        (3, 1, 64),
        (2, 2, 96),
        (2, 1, 128),
    ]
    dropout: float = 0.2
    n_classes: int = 3


class CompactNet(nn.Module):
    """RGB [0, 1] (N, 3, H, W) -> class logits (N, C, h, w); a window of `window_px` gives 1x1."""

    arch = "compact"

    def __init__(self, spec: CompactSpec | None = None):
        super().__init__()
        self.spec = spec or CompactSpec()
        self.n_classes = self.spec.n_classes
        self.register_buffer("luma", torch.tensor(LUMA).view(1, 3, 1, 1))
        blocks: list[nn.Module] = []
        c_in = 1
        for k, s, c_out in self.spec.layers:
            blocks += [
                nn.Conv2d(c_in, c_out, k, stride=s, padding=0, bias=False),
                nn.BatchNorm2d(c_out),
                nn.ReLU(inplace=True),
            ]
            c_in = c_out
        self.features = nn.Sequential(*blocks)
        self.classifier = nn.Sequential(
            nn.Dropout(self.spec.dropout), nn.Conv2d(c_in, self.spec.n_classes, 1)
        )
        self.stride_px = 1
        for _, s, _ in self.spec.layers:
            self.stride_px *= s
        self._check_geometry()

    def _check_geometry(self) -> None:
        size = self.spec.window_px
        for k, s, _ in self.spec.layers:
            if (size - k) % s:
                raise ValueError(f"window {self.spec.window_px}: a layer (k={k}, s={s}) leaves pixels unused")
            size = (size - k) // s + 1
        if size != 1:
            raise ValueError(f"window {self.spec.window_px} px gives a {size}x{size} output, not 1x1")

    @property
    def window_px(self) -> int:
        return self.spec.window_px

    def forward_map(self, x: torch.Tensor) -> torch.Tensor:
        """Logit map (N, C, h, w): entry (i, j) is the window at (stride*j, stride*i)."""
        g = (x * self.luma.to(x.dtype)).sum(dim=1, keepdim=True)
        return self.classifier(self.features((g - 0.5) / 0.25))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Class logits (N, C) of window-sized inputs."""
        out = self.forward_map(x)
        if out.shape[-2:] != (1, 1):
            raise ValueError(f"input {tuple(x.shape[-2:])} is not one window of {self.window_px} px")
        return out.flatten(1)

    def n_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())
