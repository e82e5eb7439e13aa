"""The torchvision ResNet trunk, split into its stages so that callers can stop or resume anywhere.

Stage ``k`` (1..4) is torchvision's ``layer{k}``; stage 0 is the stem (conv1, bn1, relu,
maxpool). "Stage k's map" is the output of ``layer{k}``: for an input of H x W pixels it has
``channels[k]`` channels and a spatial size of ceil(H / 2^(k+1)) x ceil(W / 2^(k+1))
(stride 4 after stage 1, 32 after stage 4). Any input size works.

Weights: ``"none"`` (random init), ``"imagenet"`` (torchvision's IMAGENET1K_V1 file, read only
from the local torch hub cache ``torch.hub.get_dir()/checkpoints/<file>``; nothing is downloaded),
or the path of a torchvision ResNet state dict (``fc.*`` keys may be absent).
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn
from torchvision.models import get_model, get_model_weights

BACKBONES = ("resnet18", "resnet34", "resnet50")
WEIGHTS_HELP = "'none', 'imagenet' or the path of a torchvision ResNet state dict"


def imagenet_weights_file(name: str) -> tuple[Path, str]:
    """Where torchvision's ImageNet weights for ``name`` must lie locally, and their URL."""
    url = get_model_weights(name).IMAGENET1K_V1.url
    return Path(torch.hub.get_dir()) / "checkpoints" / url.rsplit("/", 1)[-1], url


def _read_state_dict(name: str, weights: str) -> tuple[dict[str, torch.Tensor], Path]:
    if weights == "imagenet":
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
        if weights != "none":
            state, file = _read_state_dict(name, weights)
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
