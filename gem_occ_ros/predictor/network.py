"""The local network: a compact depthwise-separable U-Net with depth, uncertainty, semantic and confidence heads.

Output channels (at 1/4 of the input resolution, upsampled by the caller):
``0`` canonical log-depth, ``1`` log Laplace scale of the log-depth residual, ``2..12`` semantic logits of
classes 1..11, ``13`` semantic-confidence logit, ``14`` geometric-confidence logit.

Depth is predicted for a canonical camera (``fx / W == 1``) so that a network trained on one field of
view transfers to another by a focal rescale, d = d_canonical * (fx / W).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import torch
import torch.nn.functional as F  # noqa: N812 - the torch idiom
from torch import nn

from gem_occ_ros.labels import NUM_CLASSES

__all__ = ["CH_CONF_GEO", "CH_CONF_SEM", "CH_LOGB", "CH_LOGD", "CH_SEM", "NUM_OUT", "LocalNet", "NetSpec"]

CH_LOGD = 0
CH_LOGB = 1
CH_SEM = slice(2, 2 + NUM_CLASSES)
CH_CONF_SEM = 2 + NUM_CLASSES
CH_CONF_GEO = 3 + NUM_CLASSES
NUM_OUT = 4 + NUM_CLASSES

# ImageNet statistics: a neutral normalisation that does not depend on the training set.
_MEAN = (0.485, 0.456, 0.406)
_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class NetSpec:
    """Architecture hyper-parameters; saved in the weights so that a file rebuilds its own network.

    Attributes:
        widths: Channels of the stem (1/2) and the four encoder stages (1/4, 1/8, 1/16, 1/32).
        depths: Extra stride-1 blocks per encoder stage.
        dec_widths: Channels of the decoder at 1/16, 1/8 and 1/4.
        log_depth_prior: Added to the depth head so an untrained net starts near a typical room depth.
    """

    widths: tuple[int, ...] = (24, 32, 64, 160, 384)
    depths: tuple[int, ...] = (1, 2, 4, 3)
    dec_widths: tuple[int, ...] = (128, 64, 48)
    log_depth_prior: float = 0.8

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> NetSpec:
        fields: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(**fields)


class _ConvBN(nn.Sequential):
    def __init__(self, cin: int, cout: int, k: int = 3, stride: int = 1, groups: int = 1, act: bool = True) -> None:
        layers: list[nn.Module] = [
            nn.Conv2d(cin, cout, k, stride, k // 2, groups=groups, bias=False),
            nn.BatchNorm2d(cout),
        ]
        if act:
            layers.append(nn.ReLU(inplace=True))
        super().__init__(*layers)


class _DSBlock(nn.Module):
    """Depthwise 3x3 + pointwise 1x1 (MobileNet-v1 style), residual when the shape is kept."""

    def __init__(self, cin: int, cout: int, stride: int = 1) -> None:
        super().__init__()
        self.dw = _ConvBN(cin, cin, 3, stride, groups=cin)
        self.pw = _ConvBN(cin, cout, 1, act=False)
        self.residual = stride == 1 and cin == cout

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.pw(self.dw(x))
        return F.relu(y + x if self.residual else y, inplace=True)


class _Up(nn.Module):
    """Upsample to the skip's size, concatenate, fuse with a depthwise-separable block."""

    def __init__(self, cin: int, cskip: int, cout: int) -> None:
        super().__init__()
        self.fuse = nn.Sequential(_ConvBN(cin + cskip, cout, 1), _DSBlock(cout, cout))

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
        return self.fuse(torch.cat([x, skip], dim=1))


class LocalNet(nn.Module):
    """Encoder-decoder E_theta: RGB (B, 3, H, W) uint8-range float -> (B, NUM_OUT, H/4, W/4)."""

    # Buffers (register_buffer), declared for the type checker.
    mean: torch.Tensor
    std: torch.Tensor

    def __init__(self, spec: NetSpec | None = None) -> None:
        super().__init__()
        self.spec = spec = spec or NetSpec()
        w = spec.widths
        self.register_buffer("mean", torch.tensor(_MEAN).view(1, 3, 1, 1) * 255.0, persistent=False)
        self.register_buffer("std", torch.tensor(_STD).view(1, 3, 1, 1) * 255.0, persistent=False)
        self.stem = _ConvBN(3, w[0], 3, 2)
        stages = []
        for i, n in enumerate(spec.depths):
            blocks = [_DSBlock(w[i], w[i + 1], 2)] + [_DSBlock(w[i + 1], w[i + 1]) for _ in range(n)]
            stages.append(nn.Sequential(*blocks))
        self.stages = nn.ModuleList(stages)
        # Global context: room-scale depth is ambiguous locally; a pooled image summary fixes the scale.
        self.context = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Conv2d(w[4], w[4], 1), nn.ReLU(inplace=True))
        d = spec.dec_widths
        self.up3 = _Up(w[4], w[3], d[0])
        self.up2 = _Up(d[0], w[2], d[1])
        self.up1 = _Up(d[1], w[1], d[2])
        # Built in this order (block, then output conv): it fixes the random initialisation.
        head_block = _DSBlock(d[2], d[2])
        head_out = nn.Conv2d(d[2], NUM_OUT, 1)
        self.head = nn.Sequential(head_block, head_out)
        bias = head_out.bias
        assert bias is not None  # nn.Conv2d has a bias unless built with bias=False
        with torch.no_grad():
            bias.zero_()
            bias[CH_LOGD] = spec.log_depth_prior
            bias[CH_LOGB] = -1.5

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        x = (rgb - self.mean) / self.std
        x = self.stem(x)
        feats = []
        for stage in self.stages:
            x = stage(x)
            feats.append(x)
        x = x + self.context(x)
        x = self.up3(x, feats[2])
        x = self.up2(x, feats[1])
        x = self.up1(x, feats[0])
        return self.head(x)

    def num_parameters(self) -> int:
        """Number of trainable parameters."""
        return sum(p.numel() for p in self.parameters())
