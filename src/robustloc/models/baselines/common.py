"""What the baseline networks share: the window check and the frame-by-frame network contract.

A :class:`FramewiseNetwork` mixes no frames: each frame's pose depends on that frame only. Its
``trunk`` is therefore the whole per-frame network and its ``head`` only reshapes, so shared-trunk
evaluation (:mod:`robustloc.inference.sequence`) and streaming run each frame once, and
``forward`` is defined by the two, so the split is exact.
"""

from __future__ import annotations

import torch
from torch import nn

from robustloc.geometry import get_rotation_representation
from robustloc.models.backbone import MIN_IMAGE_SIZE, ResNetBackbone


def check_window(images: torch.Tensor, name: str) -> tuple[int, int]:
    """``(B, N)`` of ``images (B, N, 3, H, W)``; a one-line error naming ``name`` otherwise."""
    if images.dim() != 5 or images.shape[2] != 3:
        raise ValueError(f"{name}: images (B, N, 3, H, W) expected, got {tuple(images.shape)}")
    return images.shape[0], images.shape[1]


def check_frames(frames: torch.Tensor, name: str) -> None:
    if frames.dim() != 4 or frames.shape[1] != 3:
        raise ValueError(f"{name}.trunk: frames (M, 3, H, W) expected, got {tuple(frames.shape)}")


class FramewiseNetwork(nn.Module):
    """Base of the networks that regress each frame on its own.

    ``forward(images (B, N, 3, H, W)) -> {"L": (B, N, 3 + d)}``: columns 0:3 the normalised
    translation, 3: the rotation encoded by ``self.rotation`` (d = ``self.rotation.dim``).
    Subclasses build ``self.backbone`` and implement ``frame_outputs(frames (M, 3, H, W)) ->
    (M, K)``; ``head`` turns the per-frame rows into the output dict (K = 3 + d here).
    """

    output_level = "L"
    #: The shortest image side (px) these networks take (the trunk's).
    min_image_size = MIN_IMAGE_SIZE

    def __init__(self, backbone: str, weights: str, rotation: str) -> None:
        super().__init__()
        self.rotation = get_rotation_representation(rotation)
        self.backbone = ResNetBackbone(backbone, weights)

    def pooled(self, frames: torch.Tensor) -> torch.Tensor:
        """Global average pooled stage-4 map ``(M, C4)``."""
        return self.backbone.run(frames, 0, 4).mean(dim=(-2, -1))

    def frame_outputs(self, frames: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def trunk(self, frames: torch.Tensor) -> torch.Tensor:
        """The whole per-frame network: ``frames (M, 3, H, W) -> (M, K)``."""
        check_frames(frames, type(self).__name__)
        return self.frame_outputs(frames)

    def head(self, features: torch.Tensor) -> dict[str, torch.Tensor]:
        """Trunk rows with leading ``(B, N)`` -> ``{"L": (B, N, 3 + d)}``."""
        return {self.output_level: features}

    def forward(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        b, n = check_window(images, type(self).__name__)
        return self.head(self.trunk(images.flatten(0, 1)).unflatten(0, (b, n)))
