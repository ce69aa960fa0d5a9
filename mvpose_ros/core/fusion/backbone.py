"""SimpleBaselines pose ResNet: a ResNet body, strided deconvolutions, and a 1x1 conv to joint heatmaps.

Parameter names follow the official SimpleBaselines code (``conv1``, ``bn1``, ``layer1..4`` with
``conv1/bn1/conv2/bn2/(conv3/bn3)/downsample.0/.1`` inside blocks, ``deconv_layers.{i}``,
``final_layer``) so that official checkpoints map one to one. The heatmap stride is
``32 / 2**deconv_layers`` (4 with the standard three deconvolutions: 256 px in, 64 px out).
Input images are expected normalized the way the weights were trained (ImageNet mean/std).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import torch
from torch import nn

from mvpose_ros.errors import MvposeError

__all__ = ["BackboneConfig", "PoseResNet", "BasicBlock", "Bottleneck", "RESNET_SPECS"]

_BN_MOMENTUM = 0.1

#: ResNet depth -> (block kind, blocks per stage).
RESNET_SPECS: dict[int, tuple[str, tuple[int, int, int, int]]] = {
    18: ("basic", (2, 2, 2, 2)),
    34: ("basic", (3, 4, 6, 3)),
    50: ("bottleneck", (3, 4, 6, 3)),
    101: ("bottleneck", (3, 4, 23, 3)),
    152: ("bottleneck", (3, 8, 36, 3)),
}

#: Deconvolution kernel -> (padding, output_padding) giving an exact 2x upsampling.
_DECONV_PADDING = {4: (1, 0), 3: (1, 1), 2: (0, 0)}


@dataclass(frozen=True)
class BackboneConfig:
    """Architecture of a pose ResNet, as plain values (stored in checkpoints).

    depth: 18, 34, 50, 101 or 152. num_joints: heatmap channels (17 H36M, 20 for the official
    H36M+MPII union). base_width: channels of the stem (64 standard; smaller for CPU tests).
    deconv_layers / deconv_filters / deconv_kernel (2, 3 or 4): the upsampling head.
    final_kernel: 1 or 3. Raises MvposeError on an unsupported value, naming the field.
    """

    depth: int = 50
    num_joints: int = 17
    base_width: int = 64
    deconv_layers: int = 3
    deconv_filters: int = 256
    deconv_kernel: int = 4
    deconv_bias: bool = False
    final_kernel: int = 1

    def __post_init__(self) -> None:
        if self.depth not in RESNET_SPECS:
            raise MvposeError(f"backbone field 'depth' must be one of {sorted(RESNET_SPECS)}, got {self.depth}")
        if self.deconv_kernel not in _DECONV_PADDING:
            raise MvposeError(f"backbone field 'deconv_kernel' must be 2, 3 or 4, got {self.deconv_kernel}")
        if self.final_kernel not in (1, 3):
            raise MvposeError(f"backbone field 'final_kernel' must be 1 or 3, got {self.final_kernel}")
        for name in ("num_joints", "base_width", "deconv_filters"):
            if int(getattr(self, name)) < 1:
                raise MvposeError(f"backbone field '{name}' must be positive, got {getattr(self, name)}")
        if not 0 <= self.deconv_layers <= 5:
            raise MvposeError(f"backbone field 'deconv_layers' must be 0..5, got {self.deconv_layers}")

    @property
    def stride(self) -> int:
        """Input pixels per heatmap pixel."""
        return 2 ** (5 - self.deconv_layers)

    def to_dict(self) -> dict:
        """Plain-dict form for checkpoints."""
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict, source: str = "backbone config") -> BackboneConfig:
        """Inverse of ``to_dict``; unknown keys raise MvposeError naming ``source``."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise MvposeError(f"{source}: unknown backbone fields {unknown} (known: {sorted(known)})")
        return cls(**values)


def _bn(channels: int) -> nn.BatchNorm2d:
    return nn.BatchNorm2d(channels, momentum=_BN_MOMENTUM)


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with a residual connection (ResNet-18/34)."""

    expansion = 1

    def __init__(self, inplanes: int, planes: int, stride: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 3, stride=stride, padding=1, bias=False)
        self.bn1 = _bn(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, padding=1, bias=False)
        self.bn2 = _bn(planes)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        skip = x if self.downsample is None else self.downsample(x)
        return self.relu(out + skip)


class Bottleneck(nn.Module):
    """1x1 reduce, 3x3 (strided), 1x1 expand by 4, with a residual connection (ResNet-50+)."""

    expansion = 4

    def __init__(self, inplanes: int, planes: int, stride: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 1, bias=False)
        self.bn1 = _bn(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride=stride, padding=1, bias=False)
        self.bn2 = _bn(planes)
        self.conv3 = nn.Conv2d(planes, planes * 4, 1, bias=False)
        self.bn3 = _bn(planes * 4)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        skip = x if self.downsample is None else self.downsample(x)
        return self.relu(out + skip)


class PoseResNet(nn.Module):
    """Images (N, 3, H, W) -> heatmaps (N, J, H/stride, W/stride); see ``BackboneConfig``.

    Initialization: ResNet convolutions Kaiming-normal (fan-out; the official code starts them from
    ImageNet weights instead), BatchNorm 1/0, deconvolutions and the final conv normal(std 0.001) with
    zero bias as in SimpleBaselines, so initial heatmaps are near zero.
    """

    def __init__(self, config: BackboneConfig | None = None):
        super().__init__()
        self.config = config or BackboneConfig()
        cfg = self.config
        block = BasicBlock if RESNET_SPECS[cfg.depth][0] == "basic" else Bottleneck
        width = cfg.base_width
        self._inplanes = width
        self.conv1 = nn.Conv2d(3, width, 7, stride=2, padding=3, bias=False)
        self.bn1 = _bn(width)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        counts = RESNET_SPECS[cfg.depth][1]
        self.layer1 = self._make_stage(block, width, counts[0], 1)
        self.layer2 = self._make_stage(block, width * 2, counts[1], 2)
        self.layer3 = self._make_stage(block, width * 4, counts[2], 2)
        self.layer4 = self._make_stage(block, width * 8, counts[3], 2)
        self.deconv_layers = self._make_deconvs()
        self.final_layer = nn.Conv2d(
            self._inplanes, cfg.num_joints, cfg.final_kernel, padding=cfg.final_kernel // 2
        )
        self.reset_parameters()

    def _make_stage(self, block: type[nn.Module], planes: int, count: int, stride: int) -> nn.Sequential:
        downsample = None
        out_planes = planes * block.expansion
        if stride != 1 or self._inplanes != out_planes:
            downsample = nn.Sequential(
                nn.Conv2d(self._inplanes, out_planes, 1, stride=stride, bias=False), _bn(out_planes)
            )
        blocks = [block(self._inplanes, planes, stride, downsample)]
        self._inplanes = out_planes
        blocks += [block(out_planes, planes) for _ in range(1, count)]
        return nn.Sequential(*blocks)

    def _make_deconvs(self) -> nn.Sequential:
        cfg = self.config
        padding, output_padding = _DECONV_PADDING[cfg.deconv_kernel]
        layers: list[nn.Module] = []
        for _ in range(cfg.deconv_layers):
            layers += [
                nn.ConvTranspose2d(
                    self._inplanes, cfg.deconv_filters, cfg.deconv_kernel, stride=2, padding=padding,
                    output_padding=output_padding, bias=cfg.deconv_bias,
                ),
                _bn(cfg.deconv_filters),
                nn.ReLU(inplace=True),
            ]
            self._inplanes = cfg.deconv_filters
        return nn.Sequential(*layers)

    def reset_parameters(self) -> None:
        """Initialize as described in the class docstring."""
        for module in self.modules():
            if isinstance(module, nn.ConvTranspose2d):
                nn.init.normal_(module.weight, std=0.001)
            elif isinstance(module, nn.Conv2d):
                nn.init.kaiming_normal_(module.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(module, nn.BatchNorm2d):
                nn.init.ones_(module.weight)
                nn.init.zeros_(module.bias)
            if getattr(module, "bias", None) is not None and not isinstance(module, nn.BatchNorm2d):
                nn.init.zeros_(module.bias)
        nn.init.normal_(self.final_layer.weight, std=0.001)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(images))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return self.final_layer(self.deconv_layers(x))
