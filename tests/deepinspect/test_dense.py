"""The dense sliding window equals classifying every window on its own (FVGG and the compact model)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from deepinspect.compact import CompactNet
from deepinspect.dense import DenseClassifier, to_tensor
from deepinspect.model import FVGG


def _frame(h, w, seed=0):
    """A textured frame with a dark crack-like line (so the windows differ)."""
    import cv2

    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.integers(60, 200, (h, w), dtype=np.uint8), (0, 0), 2.0)
    cv2.line(img, (5, h // 3), (w - 5, 2 * h // 3), 20, 2)
    return img


def _spread_head(model: FVGG) -> None:
    """Random fully connected weights large enough that window probabilities vary."""
    torch.manual_seed(1)
    for layer in (model.vgg.classifier[0], model.vgg.classifier[3], model.vgg.classifier[6]):
        torch.nn.init.normal_(layer.weight, 0.0, 3.0 / np.sqrt(layer.in_features))
        torch.nn.init.zeros_(layer.bias)


@pytest.fixture(scope="module")
def fvgg():
    torch.set_num_threads(2)
    m = FVGG.from_init("hed" if _has_hed() else "scratch")
    _spread_head(m)
    return m.eval()


def _has_hed() -> bool:
    from deepinspect.weights import hed_weights_path

    return hed_weights_path() is not None


def test_fvgg_dense_equals_per_window_crops_with_context(fvgg):
    frame = _frame(136, 200)
    dense = DenseClassifier(fvgg, window_px=100)
    p, grid = dense.prob_map(frame)
    q, _ = dense.naive_prob_map(frame)
    assert p.shape == (2, 4, 3)  # pool5 4x6 cells, windows of 3x3 cells
    assert list(grid.x0) == [0, 32, 64, 96] and grid.window_px == 100
    assert np.abs(p - q).max() < 1e-4
    assert p[..., 1].std() > 1e-3  # the windows do differ


def test_fvgg_fc_as_convolution_equals_the_classifier_on_pool5(fvgg):
    """Folding the adaptive pooling into fc6 is exact for 100 and 130 px windows."""
    dense = DenseClassifier(fvgg, window_px=130)
    pool5 = torch.relu(torch.randn(2, 512, 4, 4))
    with torch.no_grad():
        ref = fvgg.vgg.classifier(torch.flatten(fvgg.vgg.avgpool(pool5), 1))
        conv = dense._fvgg_fc_convs(pool5)[:, :, 0, 0]
    assert torch.allclose(ref, conv, atol=1e-4)


def test_fvgg_takes_100_and_130_inputs(fvgg):
    with torch.no_grad():
        assert fvgg(torch.rand(2, 3, 100, 100)).shape == (2, 3)
        assert fvgg(torch.rand(1, 3, 130, 130)).shape == (1, 3)


def test_compact_dense_equals_bare_crops():
    torch.manual_seed(0)
    net = CompactNet()
    for m in net.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.normal_(0, 0.2)
            m.running_var.uniform_(0.2, 0.6)
            m.weight.data.uniform_(0.5, 2.0)
    net.eval()
    frame = _frame(150, 230, seed=2)
    dense = DenseClassifier(net)
    p, grid = dense.prob_map(frame)
    assert p.shape == ((150 - 64) // 16 + 1, (230 - 64) // 16 + 1, 3)
    x = to_tensor(frame)
    crops = torch.cat([x[..., y : y + 64, xx : xx + 64] for y in grid.y0 for xx in grid.x0])
    q = dense.crop_prob(crops).reshape(p.shape)
    assert np.abs(p - q).max() < 1e-4
    assert p.std() > 1e-3


def test_compact_geometry_is_checked():
    from deepinspect.compact import CompactSpec

    with pytest.raises(ValueError, match="window"):
        CompactNet(CompactSpec(window_px=60))
