"""The DeepWay network (paper, "Network Design" and "Training"), in PyTorch.

Imported only by training code: the runtime uses the exported ONNX model through
onnxruntime and never needs torch.

Architecture (input 1 x H x W occupancy grid in [0, 1], H and W multiples of 16):
- stem: 7x7 convolution with stride 2, 16 filters, Mish (the first compression);
- 3 residual reduction modules, each: 5x5 convolution (16 filters, Mish), channel + spatial
  attention (CBAM with Woo et al.'s defaults: reduction ratio 16, 7x7 spatial kernel), a
  residual sum with the module's input, then a stride-2 reduction (a 5x5 convolution plus a
  strided 1x1 shortcut, Mish). After stem and modules the grid is H/16 x W/16 = 2k smaller;
- a 5x5 transpose convolution with stride 2 back to stride k = 8, concatenated with the
  output of the previous module (the skip connection of the paper), then a 3x3 convolution
  (the paper's last kernel of 3);
- a 1x1 head: sigmoid for the confidence P(u), tanh for the corrections (dx, dy).
Output: 3 x H/8 x W/8 = [P, dx, dy]; decoded by ``deepway_gis.detect.decode``.

One deliberate addition to the paper: batch normalisation after each convolution, which makes
the short CPU training budget converge faster; in eval mode it is a per-channel affine that the
ONNX runtime folds into the convolutions, so inference cost is unchanged.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

K = 8  # output stride (paper: k = 8)
FILTERS = 16  # paper: 16 filters in every inner convolution
KERNEL = 5  # paper: kernel 5 in every inner convolution
LAMBDA_WP = 0.7  # paper eq. 3
LAMBDA_NOWP = 0.3


class Mish(nn.Module):
    """Mish, x tanh(softplus(x)) (Misra 2019), with an ONNX form that runs fast.

    Training uses PyTorch's fused kernel. In ONNX export the same function is written with
    one exponential: tanh(log(1 + e)) = n / (n + 2) with n = e (e + 2), e = exp(x), x clamped
    at 20 (where the ratio is 1 in float32). onnxruntime's Softplus was 60% of the inference
    time of the whole network; this form is several times cheaper.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if torch.onnx.is_in_onnx_export():
            e = torch.exp(torch.clamp(x, max=20.0))
            n = e * (e + 2.0)
            return x * n / (n + 2.0)
        return F.mish(x)


def _conv(cin: int, cout: int, kernel: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, kernel, stride=stride, padding=kernel // 2, bias=False),
        nn.BatchNorm2d(cout),
        Mish(),
    )


class ChannelAttention(nn.Module):
    """CBAM channel attention: shared MLP over average- and max-pooled features."""

    def __init__(self, channels: int, ratio: int = 16):
        super().__init__()
        hidden = max(1, channels // ratio)
        self.mlp = nn.Sequential(nn.Conv2d(channels, hidden, 1), nn.ReLU(), nn.Conv2d(hidden, channels, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        avg = self.mlp(F.adaptive_avg_pool2d(x, 1))
        mx = self.mlp(F.adaptive_max_pool2d(x, 1))
        return x * torch.sigmoid(avg + mx)


class SpatialAttention(nn.Module):
    """CBAM spatial attention: 7x7 convolution over channel-wise mean and max."""

    def __init__(self, kernel: int = 7):
        super().__init__()
        self.conv = nn.Conv2d(2, 1, kernel, padding=kernel // 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        pooled = torch.cat([x.mean(dim=1, keepdim=True), x.amax(dim=1, keepdim=True)], dim=1)
        return x * torch.sigmoid(self.conv(pooled))


class ReductionModule(nn.Module):
    """Residual reduction module: conv + CBAM with a residual sum, then a stride-2 reduction."""

    def __init__(self, channels: int = FILTERS, kernel: int = KERNEL):
        super().__init__()
        self.conv = _conv(channels, channels, kernel)
        self.channel = ChannelAttention(channels)
        self.spatial = SpatialAttention()
        self.reduce = _conv(channels, channels, kernel, stride=2)
        self.shortcut = _conv(channels, channels, 1, stride=2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.spatial(self.channel(self.conv(x)))
        return self.reduce(x) + self.shortcut(x)


class DeepWayNet(nn.Module):
    def __init__(self, filters: int = FILTERS, kernel: int = KERNEL, modules: int = 3):
        super().__init__()
        self.stem = _conv(1, filters, 7, stride=2)
        self.blocks = nn.ModuleList(ReductionModule(filters, kernel) for _ in range(modules))
        self.up = nn.ConvTranspose2d(filters, filters, kernel, stride=2, padding=kernel // 2, output_padding=1)
        self.up_act = nn.Sequential(nn.BatchNorm2d(filters), Mish())
        self.merge = _conv(2 * filters, filters, 3)
        self.head = nn.Conv2d(filters, 3, 1)
        with torch.no_grad():  # start with P(u) ~ 0.02 everywhere: waypoints are rare cells
            self.head.bias[0] = -4.0

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.stem(x)
        skips = []
        for block in self.blocks:
            x = block(x)
            skips.append(x)
        x = self.merge(torch.cat([self.up_act(self.up(x)), skips[-2]], dim=1))
        out = self.head(x)
        return torch.cat([torch.sigmoid(out[:, :1]), torch.tanh(out[:, 1:])], dim=1)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def deepway_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Paper eq. 3: squared error, weighted 0.7 in cells with a waypoint, 0.3 elsewhere.

    pred, target: (B, 3, U_h, U_w) = [P, dx, dy]. In cells with a waypoint all three channels
    are regressed; in cells without one only the confidence (the corrections are undefined).
    Summed over cells and averaged over the batch.
    """
    has_wp = target[:, :1]
    err_conf = (pred[:, :1] - target[:, :1]) ** 2
    err_xy = ((pred[:, 1:] - target[:, 1:]) ** 2).sum(dim=1, keepdim=True)
    loss = LAMBDA_WP * has_wp * (err_conf + err_xy) + LAMBDA_NOWP * (1 - has_wp) * err_conf
    return loss.sum(dim=(1, 2, 3)).mean()


def encode_targets(xy, height: int, width: int, k: int = K):
    """Ground truth (N, 2) continuous px -> target grid (3, H/k, W/k) = [P, dx, dy] (numpy).

    Inverse of paper eq. 1: cell = floor(p / k), Delta = 2 (p / k - cell) - 1. Points outside
    the grid are dropped; when two fall in one cell the later one wins (rare: it needs two
    waypoints closer than k px).
    """
    import numpy as np

    uh, uw = height // k, width // k
    target = np.zeros((3, uh, uw), np.float32)
    if len(xy) == 0:
        return target
    xy = np.asarray(xy, float)
    col = np.floor(xy[:, 0] / k).astype(int)
    row = np.floor(xy[:, 1] / k).astype(int)
    ok = (col >= 0) & (col < uw) & (row >= 0) & (row < uh)
    col, row, p = col[ok], row[ok], xy[ok]
    target[0, row, col] = 1.0
    target[1, row, col] = 2.0 * (p[:, 0] / k - col) - 1.0
    target[2, row, col] = 2.0 * (p[:, 1] / k - row) - 1.0
    return target
