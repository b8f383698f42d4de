"""FVGG: torchvision's VGG-16 with its first weight layers frozen and the last fully connected
layer replaced by one output per class (the CSSC paper's fine-tuned VGG-16).

The network takes RGB images in [0, 1] (N, 3, H, W) of any size (torchvision's adaptive pooling
before fc6); the input convention of the initial weights (Caffe BGR/mean for HED, ImageNet
mean/std for torchvision) is applied inside. It is split in two at the last frozen layer:
`trunk` (fixed, its outputs can be cached) and `head` (trained).

Weight layers are counted as in the paper: conv1_1 .. conv5_3 are 1..13, fc6 fc7 fc8 are 14..16.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torchvision

from deepinspect.weights import CONVENTIONS, InitWeights, InputConvention, normalise, resolve_init

CONV_FEATURE_INDEX = (0, 2, 5, 7, 10, 12, 14, 17, 19, 21, 24, 26, 28)  # vgg16.features index of conv k+1
N_WEIGHT_LAYERS = 16


class InputNorm(nn.Module):
    """RGB [0, 1] -> the network's input convention (a fixed, saved layer)."""

    def __init__(self, convention: InputConvention):
        super().__init__()
        self.convention_name = convention.name
        self.bgr = convention.bgr
        self.register_buffer("scale", torch.tensor(convention.scale))
        self.register_buffer("mean", torch.tensor(convention.mean).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(convention.std).view(1, 3, 1, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.bgr:
            x = x.flip(1)
        return (x * self.scale.to(x.dtype) - self.mean.to(x.dtype)) / self.std.to(x.dtype)


class FVGG(nn.Module):
    """VGG-16 for window classification; `frozen_layers` first weight layers are not trained."""

    arch = "fvgg"

    def __init__(
        self, n_classes: int = 3, frozen_layers: int = 11, convention: InputConvention | None = None
    ):
        super().__init__()
        if not 0 <= frozen_layers <= 13:
            raise ValueError(f"frozen_layers must be 0..13 (the convolution layers), got {frozen_layers}")
        vgg = torchvision.models.vgg16(weights=None)
        vgg.classifier[6] = nn.Linear(4096, n_classes)
        self.vgg = vgg
        self.norm = InputNorm(convention or CONVENTIONS["imagenet_rgb"])
        self.n_classes = n_classes
        self.frozen_layers = frozen_layers
        self.split_index = 0 if frozen_layers == 0 else CONV_FEATURE_INDEX[frozen_layers - 1] + 2
        self._freeze()

    def _freeze(self) -> None:
        for i, layer in enumerate(self.vgg.features):
            for p in layer.parameters():
                p.requires_grad_(i >= self.split_index)

    # ------------------------------------------------------------ two halves
    def trunk(self, x: torch.Tensor) -> torch.Tensor:
        """Frozen part: RGB [0, 1] -> feature map after weight layer `frozen_layers` (its ReLU included)."""
        return self.vgg.features[: self.split_index](self.norm(x))

    def head(self, f: torch.Tensor) -> torch.Tensor:
        """Trained part: trunk features -> class logits (N, n_classes)."""
        f = self.vgg.features[self.split_index :](f)
        return self.vgg.classifier(torch.flatten(self.vgg.avgpool(f), 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.trunk(x))

    def trainable_parameters(self) -> list[nn.Parameter]:
        return [p for p in self.parameters() if p.requires_grad]

    def head_state_dict(self) -> dict[str, torch.Tensor]:
        """The trained tensors only (the trunk comes from the initial weights)."""
        names = {n for n, p in self.named_parameters() if p.requires_grad}
        return {k: v for k, v in self.state_dict().items() if k in names}

    @classmethod
    def from_init(
        cls, init: str | InitWeights = "auto", n_classes: int = 3, frozen_layers: int = 11, seed: int = 0
    ) -> FVGG:
        """A new FVGG with initial weights from `init` (see deepinspect.weights.resolve_init)."""
        w = resolve_init(init) if isinstance(init, str) else init
        torch.manual_seed(seed)
        model = cls(n_classes, frozen_layers, w.convention)
        sd = {("vgg." + k): v for k, v in w.state_dict.items() if not k.startswith("classifier.6")}
        _missing, unexpected = model.load_state_dict(sd, strict=False)
        if unexpected:
            raise ValueError(f"unexpected tensors in the {w.source} weights: {unexpected[:4]}")
        model.init_source = w.source
        model.init_origin = w.origin
        return model


def normalised(x: torch.Tensor, convention_name: str) -> torch.Tensor:
    return normalise(x, CONVENTIONS[convention_name])
