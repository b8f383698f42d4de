"""Dense sliding windows: the convolution trunk runs once per frame and the fully connected layers
run as convolutions over its feature map, so every window at the network's stride comes from one
pass. `naive_prob_map` computes the same windows one by one, as the reference.

FVGG: fc6 becomes a k x k convolution over the pool5 map (k = window // 32; torchvision's adaptive
average pooling to 7x7 is linear and folded into the kernel), fc7 and fc8 1x1 convolutions; a window
at (32 j, 32 i) of the frame is pool5 cells [i, i+k) x [j, j+k). VGG pads every convolution, so a
window's features depend on the pixels around it (its receptive field reaches 90 px beyond the
window): the per-window reference therefore crops the window with a 96 px margin of context (clipped
at the frame border, where the padding is the same as the frame's), and both agree to float rounding.
Classifying a bare 100x100 crop is a different computation (zero padding instead of context);
`crop_prob` gives it for comparison.

CompactNet has no padding and a receptive field equal to its window, so its dense map equals
classifying every bare crop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812 (torch convention)

from deepinspect.compact import CompactNet
from deepinspect.model import FVGG

FVGG_STRIDE_PX = 32
FVGG_CONTEXT_PX = 96  # >= the 90 px the padded convolutions reach beyond a pool5 cell, a multiple of 32


@dataclass
class WindowGrid:
    """Windows of one dense pass in the (rescaled) frame: window (i, j) has its corner at (x0[j], y0[i])."""

    x0: np.ndarray  # (w,) int
    y0: np.ndarray  # (h,) int
    window_px: int
    stride_px: int


def to_tensor(frame: np.ndarray) -> torch.Tensor:
    """(1, 3, H, W) float RGB [0, 1] from an (H, W) gray or (H, W, 3) RGB uint8 frame."""
    if frame.ndim == 2:
        frame = np.repeat(frame[..., None], 3, axis=2)
    if frame.dtype == np.uint8:
        x = torch.from_numpy(np.ascontiguousarray(frame)).float().div_(255.0)
    else:
        x = torch.from_numpy(np.ascontiguousarray(frame, dtype=np.float32))
    return x.permute(2, 0, 1)[None]


class DenseClassifier:
    """Window probabilities over a whole frame for an FVGG or a CompactNet."""

    def __init__(self, model: FVGG | CompactNet, window_px: int | None = None, precision: str = "fp32"):
        self.model = model.eval()
        self.precision = precision
        if isinstance(model, CompactNet):
            self.window_px = model.window_px
            self.stride_px = model.stride_px
        elif isinstance(model, FVGG):
            self.window_px = int(window_px or getattr(model, "input_size", 100))
            self.stride_px = FVGG_STRIDE_PX
            self._k = self.window_px // FVGG_STRIDE_PX
            if self._k < 1:
                raise ValueError(f"FVGG window {self.window_px} px is smaller than its stride (32 px)")
            self._build_fvgg_convs()
        else:
            raise TypeError(f"no dense form for {type(model).__name__}")

    # -------------------------------------------------------------- FVGG
    def _build_fvgg_convs(self) -> None:
        vgg = self.model.vgg
        k = self._k
        fc6, fc7, fc8 = vgg.classifier[0], vgg.classifier[3], vgg.classifier[6]
        out_hw = vgg.avgpool.output_size
        out_hw = (out_hw, out_hw) if isinstance(out_hw, int) else tuple(out_hw)
        # The pooling maps the k x k pool5 window to 7x7 linearly: P[(u, v) of k x k] -> 7x7 map.
        basis = torch.eye(k * k).view(k * k, 1, k, k)
        pooled = F.adaptive_avg_pool2d(basis, out_hw).view(k * k, out_hw[0] * out_hw[1])
        w6 = fc6.weight.detach().view(fc6.out_features, 512, out_hw[0] * out_hw[1])
        kernel = torch.einsum("ocq,pq->ocp", w6, pooled).reshape(fc6.out_features, 512, k, k)
        self._fc6 = (kernel.contiguous(), fc6.bias.detach().clone())
        self._fc7 = (fc7.weight.detach().view(*fc7.weight.shape, 1, 1).clone(), fc7.bias.detach().clone())
        self._fc8 = (fc8.weight.detach().view(*fc8.weight.shape, 1, 1).clone(), fc8.bias.detach().clone())

    def _fvgg_pool5(self, x: torch.Tensor) -> torch.Tensor:
        if self.precision == "bf16":
            from deepinspect.features import bf16_trunk

            f = bf16_trunk(self.model)(x.to(torch.bfloat16).contiguous(memory_format=torch.channels_last))
            return self.model.vgg.features[self.model.split_index :](f.float().contiguous())
        return self.model.vgg.features(self.model.norm(x))

    def _fvgg_fc_convs(self, pool5: torch.Tensor) -> torch.Tensor:
        h = F.relu(F.conv2d(pool5, *self._fc6))
        h = F.relu(F.conv2d(h, *self._fc7))
        return F.conv2d(h, *self._fc8)

    # -------------------------------------------------------------- public
    def logit_map(self, frame: torch.Tensor) -> torch.Tensor:
        """(C, h, w) logits of every window of a (1, 3, H, W) RGB [0, 1] frame."""
        with torch.no_grad():
            if isinstance(self.model, CompactNet):
                return self.model.forward_map(frame)[0]
            return self._fvgg_fc_convs(self._fvgg_pool5(frame))[0]

    def prob_map(self, frame: np.ndarray | torch.Tensor) -> tuple[np.ndarray, WindowGrid]:
        """(h, w, C) window probabilities and their grid, in one pass over the frame."""
        x = frame if isinstance(frame, torch.Tensor) else to_tensor(frame)
        if x.shape[-1] < self.window_px or x.shape[-2] < self.window_px:
            return np.zeros((0, 0, self.model.n_classes), np.float32), self.grid(0, 0)
        p = torch.softmax(self.logit_map(x), dim=0).permute(1, 2, 0).numpy()
        return p, self.grid(p.shape[0], p.shape[1])

    def grid(self, h: int, w: int) -> WindowGrid:
        s = self.stride_px
        return WindowGrid(np.arange(w) * s, np.arange(h) * s, self.window_px, s)

    def crop_prob(self, crops: torch.Tensor) -> np.ndarray:
        """(N, C) probabilities of bare window crops (N, 3, window, window)."""
        with torch.no_grad():
            return torch.softmax(self.model(crops), dim=1).numpy()

    def naive_prob_map(self, frame: np.ndarray | torch.Tensor) -> tuple[np.ndarray, WindowGrid]:
        """The reference: every window of `prob_map` computed on its own crop (FVGG: with context)."""
        x = frame if isinstance(frame, torch.Tensor) else to_tensor(frame)
        H, W = x.shape[-2:]
        n_h, n_w = self._n_windows(H, W)
        p = np.zeros((n_h, n_w, self.model.n_classes), np.float32)
        win, s = self.window_px, self.stride_px
        for i in range(n_h):
            for j in range(n_w):
                y0, x0 = i * s, j * s
                if isinstance(self.model, CompactNet):
                    p[i, j] = self.crop_prob(x[..., y0 : y0 + win, x0 : x0 + win])[0]
                    continue
                m = FVGG_CONTEXT_PX
                cy, cx = max(0, y0 - m), max(0, x0 - m)
                crop = x[..., cy : min(H, y0 + win + m), cx : min(W, x0 + win + m)]
                with torch.no_grad():
                    pool5 = self._fvgg_pool5(crop)
                    iy, ix = (y0 - cy) // s, (x0 - cx) // s
                    cell = pool5[..., iy : iy + self._k, ix : ix + self._k]
                    p[i, j] = torch.softmax(self._fvgg_fc_convs(cell)[0, :, 0, 0], dim=0).numpy()
        return p, self.grid(n_h, n_w)

    def _n_windows(self, H: int, W: int) -> tuple[int, int]:
        if isinstance(self.model, CompactNet):
            return (
                (H - self.window_px) // self.stride_px + 1 if self.window_px <= H else 0,
                (W - self.window_px) // self.stride_px + 1 if self.window_px <= W else 0,
            )
        # pool5 has floor(n / 32) cells (five floor-halvings), a window spans k of them
        return max(0, H // 32 - self._k + 1), max(0, W // 32 - self._k + 1)
