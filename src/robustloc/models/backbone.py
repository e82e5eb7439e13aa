"""The torchvision ResNet trunk, split into its stages so that callers can stop or resume anywhere.

Stage ``k`` (1..4) is torchvision's ``layer{k}``; stage 0 is the stem (conv1, bn1, relu,
maxpool). "Stage k's map" is the output of ``layer{k}``: for an input of H x W pixels it has
``channels[k]`` channels and a spatial size of ceil(H / 2^(k+1)) x ceil(W / 2^(k+1))
(stride 4 after stage 1, 32 after stage 4). Any input size works.

Weights: ``"none"`` (random init), ``"imagenet"`` (torchvision's IMAGENET1K_V1 file, read only
from the local torch hub cache ``torch.hub.get_dir()/checkpoints/<file>``; nothing is downloaded),
``"synthetic"`` (the trunk that ``robustloc-pretrain`` trained on procedural towns, read from
``$ROBUSTLOC_PRETRAINED_DIR``, default ``data/pretrained``: :func:`synthetic_weights_file`), or
the path of a torchvision ResNet state dict (``fc.*`` keys may be absent).
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
from torch import nn
from torchvision.models import get_model, get_model_weights

BACKBONES = ("resnet18", "resnet34", "resnet50")
WEIGHTS_HELP = "'none', 'imagenet', 'synthetic' or the path of a torchvision ResNet state dict"
#: Where ``weights="synthetic"`` looks when $ROBUSTLOC_PRETRAINED_DIR is not set.
DEFAULT_PRETRAINED_DIR = "data/pretrained"
#: The shortest image side (px) a ResNet trunk is meaningful at: one stage-3 cell (stride 16).
#: Below it the trunk's maps are mostly padding, so every network refuses smaller images.
MIN_IMAGE_SIZE = 16


def imagenet_weights_file(name: str) -> tuple[Path, str]:
    """Where torchvision's ImageNet weights for ``name`` must lie locally, and their URL."""
    url = get_model_weights(name).IMAGENET1K_V1.url
    return Path(torch.hub.get_dir()) / "checkpoints" / url.rsplit("/", 1)[-1], url


def synthetic_weights_file(name: str) -> Path:
    """Where the synthetic-pretrained trunk ``name`` lies: ``synthetic-<name>.pth`` in
    ``$ROBUSTLOC_PRETRAINED_DIR`` (default ``data/pretrained``)."""
    folder = os.environ.get("ROBUSTLOC_PRETRAINED_DIR") or DEFAULT_PRETRAINED_DIR
    return Path(folder).expanduser() / f"synthetic-{name}.pth"


def torchvision_state_dict(backbone: ResNetBackbone) -> dict[str, torch.Tensor]:
    """The trunk's weights under torchvision's ResNet names (``conv1.*``, ``bn1.*``,
    ``layer{k}.*``), which ``weights=<path>`` reads back."""
    names = {"0.0.": "conv1.", "0.1.": "bn1.", **{f"{k}.": f"layer{k}." for k in range(1, 5)}}
    out = {}
    for key, value in backbone.stages.state_dict().items():
        prefix = next(p for p in names if key.startswith(p))
        out[names[prefix] + key[len(prefix):]] = value.detach().clone()
    return out


def _read_state_dict(name: str, weights: str) -> tuple[dict[str, torch.Tensor], Path]:
    if weights == "synthetic":
        file = synthetic_weights_file(name)
        if not file.is_file():
            raise FileNotFoundError(
                f"backbone weights 'synthetic' for {name}: {file} does not exist; make it with "
                f"`robustloc-pretrain --backbone {name}` (or set ROBUSTLOC_PRETRAINED_DIR to the "
                "folder that holds it, or pass weights='none')"
            )
    elif weights == "imagenet":
        file, url = imagenet_weights_file(name)
        if not file.is_file():
            raise FileNotFoundError(
                f"backbone weights 'imagenet' for {name}: {file} does not exist and nothing is "
                f"downloaded at run time; fetch {url} and put it at {file} "
                f"(or pass weights=<path of a state dict>, or weights='none')"
            )
    else:
        file = Path(weights).expanduser()
        if not file.is_file():
            raise FileNotFoundError(
                f"backbone weights: {file} does not exist (expected {WEIGHTS_HELP})"
            )
    try:
        state = torch.load(file, map_location="cpu", weights_only=True)
    except Exception as err:
        raise ValueError(
            f"backbone weights: {file} is not a readable torch state dict ({err})"
        ) from err
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ValueError(f"backbone weights: {file} does not hold a state dict of tensors")
    return state, file


class ResNetBackbone(nn.Module):
    """A torchvision ResNet without its pooling and classifier, run stage by stage.

    ``forward(images (M, 3, H, W), stages=(3, 4)) -> {k: (M, channels[k], h_k, w_k)}``.
    ``run(x, first, last)`` applies stages ``first..last`` (0 = stem) to ``x``, so
    ``run(run(x, 0, 2), 3, 4) == run(x, 0, 4)``.
    """

    def __init__(self, name: str = "resnet34", weights: str = "none") -> None:
        super().__init__()
        if name not in BACKBONES:
            raise ValueError(f"backbone: unknown name '{name}', expected one of {BACKBONES}")
        resnet = get_model(name, weights=None)
        #: The file the initial weights came from (None: random initialisation).
        self.weights_file: Path | None = None
        if weights != "none":
            state, file = _read_state_dict(name, weights)
            self.weights_file = file
            try:
                missing, unexpected = resnet.load_state_dict(state, strict=False)
            except RuntimeError as err:
                raise ValueError(f"backbone weights: {file} does not fit {name}: {err}") from err
            missing = [k for k in missing if not k.startswith("fc.")]
            if missing or unexpected:
                raise ValueError(
                    f"backbone weights: {file} is not a {name} state dict "
                    f"(missing {missing[:3]}, unexpected {unexpected[:3]})"
                )
        self.name = name
        self.frozen_stage = -1
        self.frozen_batchnorm = False
        self.stages = nn.ModuleList(
            [
                nn.Sequential(resnet.conv1, resnet.bn1, resnet.relu, resnet.maxpool),
                resnet.layer1,
                resnet.layer2,
                resnet.layer3,
                resnet.layer4,
            ]
        )
        expansion = resnet.layer1[0].expansion
        self.channels: dict[int, int] = {
            0: 64,
            **{k: 64 * 2 ** (k - 1) * expansion for k in range(1, 5)},
        }

    def freeze(self, last_stage: int = -1, batchnorm: bool = False) -> None:
        """Fine-tuning practice for a pretrained trunk: stages ``0..last_stage`` get no gradient
        and keep their BatchNorm statistics (-1: none); with ``batchnorm`` every BatchNorm of
        the trunk keeps its running statistics (its affine weights still train). Frozen stages
        cost no backward pass, the larger share of a training step at small image sizes."""
        if not -1 <= last_stage <= 4:
            raise ValueError(f"backbone.freeze: last_stage must be -1..4, got {last_stage}")
        self.frozen_stage = last_stage
        self.frozen_batchnorm = batchnorm
        for stage in self.stages[: last_stage + 1]:
            stage.requires_grad_(False)
        self.train(self.training)

    def train(self, mode: bool = True) -> ResNetBackbone:
        super().train(mode)
        if mode:
            for stage in self.stages[: self.frozen_stage + 1]:
                stage.eval()
            if self.frozen_batchnorm:
                for m in self.modules():
                    if isinstance(m, nn.modules.batchnorm._BatchNorm):
                        m.eval()
        return self

    def run(self, x: torch.Tensor, first: int, last: int) -> torch.Tensor:
        """Apply stages ``first..last`` (inclusive; 0 is the stem) to ``x``."""
        if not 0 <= first <= last <= 4:
            raise ValueError(f"backbone.run: need 0 <= first <= last <= 4, got {first}, {last}")
        for stage in self.stages[first : last + 1]:
            x = stage(x)
        return x

    def forward(
        self, images: torch.Tensor, stages: tuple[int, ...] = (3, 4)
    ) -> dict[int, torch.Tensor]:
        if not stages or not set(stages) <= {0, 1, 2, 3, 4}:
            raise ValueError(f"backbone: stages must be a non-empty subset of 0..4, got {stages}")
        maps: dict[int, torch.Tensor] = {}
        x = images
        for k in range(max(stages) + 1):
            x = self.stages[k](x)
            if k in stages:
                maps[k] = x
        return maps
