"""Per-frame image transforms of a window (kornia): resize, crop, colour jitter, noise, normalise.

Presets (``augmentation``), applied only to training windows; validation, test and predict windows
always get the deterministic centre crop:

- ``more``: the paper's augmentation, as in the public RobustLoc code: an independent random crop
  per frame and ``ColorJitter(brightness=1, contrast=1, saturation=1, hue=0.5)`` per frame.
- ``less``: random crop per frame and a mild jitter ``(0.3, 0.3, 0.3, 0.05)``. The paper's
  ablation ("less augmentation") does not say what it removed; this is our reading.
- ``none``: centre crop only.
- ``noisy``: ``more`` plus additive Gaussian pixel noise (std ``noise_std`` on the [0, 1] scale,
  on half of the frames), the "noisy training" of the Perturbed RobotCar Hard (+ noisy training)
  setting. The default std 0.18 is ImageNet-C ``gaussian_noise`` severity 3, the Hard test default.

Pixels are normalised with the ImageNet mean/std, which the pretrained ResNet backbones expect.

Resize, crop, noise and normalisation are kornia's. The colour jitter follows torchvision's
``ColorJitter`` exactly (per-frame factors, the four adjustments in a random order), with
torchvision's functional brightness/contrast/saturation and OpenCV's float HSV conversion for the
hue, which gives torchvision's result and was chosen for its speed on the CPU
(``benchmarks/bench_data.py`` measures the whole loader).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import kornia.augmentation as K
import numpy as np
import torch
import torchvision.transforms.v2.functional as TF
from kornia.enhance import Normalize
from kornia.geometry.transform import resize
from torch import Tensor, nn

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class AugmentationPreset:
    """What a preset does to a training frame."""

    random_crop: bool
    jitter: tuple[float, float, float, float] | None  # brightness, contrast, saturation, hue
    noise: bool


AUGMENTATIONS: dict[str, AugmentationPreset] = {
    "more": AugmentationPreset(random_crop=True, jitter=(1.0, 1.0, 1.0, 0.5), noise=False),
    "less": AugmentationPreset(random_crop=True, jitter=(0.3, 0.3, 0.3, 0.05), noise=False),
    "none": AugmentationPreset(random_crop=False, jitter=None, noise=False),
    "noisy": AugmentationPreset(random_crop=True, jitter=(1.0, 1.0, 1.0, 0.5), noise=True),
}


def get_augmentation(name: str) -> AugmentationPreset:
    """The preset called ``name``; ValueError naming the choices otherwise."""
    if name not in AUGMENTATIONS:
        raise ValueError(f"augmentation: expected one of {sorted(AUGMENTATIONS)}, got {name!r}")
    return AUGMENTATIONS[name]


def adjust_hue(frame: Tensor, shift: float) -> Tensor:
    """Shift the hue of a float RGB frame (3, H, W) in [0, 1] by ``shift`` turns (|shift| <= 0.5).

    Same result as ``torchvision.transforms.v2.functional.adjust_hue``, through OpenCV's HSV.
    """
    rgb = np.ascontiguousarray(frame.permute(1, 2, 0).numpy(), dtype=np.float32)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    hsv[..., 0] = (hsv[..., 0] + 360.0 * shift) % 360.0
    return torch.from_numpy(cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)).permute(2, 0, 1)


class ColorJitter(nn.Module):
    """torchvision's ``ColorJitter`` drawn independently for every frame of (N, 3, H, W) in [0, 1].

    Factors: brightness, contrast, saturation uniform in ``[max(0, 1 - v), 1 + v]``, hue shift
    uniform in ``[-hue, hue]``; the four adjustments are applied in a random order per frame.
    Randomness from torch's global generator.
    """

    def __init__(self, brightness: float = 0.0, contrast: float = 0.0, saturation: float = 0.0,
                 hue: float = 0.0) -> None:
        super().__init__()
        if min(brightness, contrast, saturation) < 0 or not 0 <= hue <= 0.5:
            raise ValueError("ColorJitter: expected non-negative factors and hue in [0, 0.5], got "
                             f"{brightness}, {contrast}, {saturation}, {hue}")
        self.ranges = [(max(0.0, 1 - v), 1 + v) for v in (brightness, contrast, saturation)]
        self.hue = hue

    def forward(self, frames: Tensor) -> Tensor:
        ops = (TF.adjust_brightness, TF.adjust_contrast, TF.adjust_saturation, adjust_hue)
        out = []
        for frame in frames:
            u = torch.rand(4)
            factors = [lo + float(u[i]) * (hi - lo) for i, (lo, hi) in enumerate(self.ranges)]
            factors.append((2 * float(u[3]) - 1) * self.hue)
            for i in torch.randperm(4).tolist():
                if factors[i] != (0.0 if i == 3 else 1.0):
                    frame = ops[i](frame, factors[i])
            out.append(frame.clamp(0.0, 1.0))
        return torch.stack(out)


class FrameTransform(nn.Module):
    """uint8 frames (N, 3, H, W) -> float32 normalised frames (N, 3, crop, crop).

    Each frame is resized so that its shorter side is ``image_size`` (skipped when it already is),
    then cropped to a ``crop_size`` square (default ``image_size``, the reference's 128 x 128):
    randomly and independently per frame when ``train`` and the preset asks for it, centred
    otherwise. Randomness comes from torch's global generator (seeded per DataLoader worker).
    """

    def __init__(
        self,
        image_size: int = 128,
        crop_size: int | None = None,
        augmentation: str = "none",
        train: bool = False,
        noise_std: float = 0.18,
    ) -> None:
        super().__init__()
        if image_size < 1:
            raise ValueError(f"image_size: expected a positive int, got {image_size}")
        crop = image_size if crop_size is None else crop_size
        if not 1 <= crop <= image_size:
            raise ValueError(f"crop_size: expected 1..image_size ({image_size}), got {crop_size}")
        preset = get_augmentation(augmentation)
        self.image_size = image_size
        self.crop_size = crop
        self.train_mode = train
        active = preset if train else AUGMENTATIONS["none"]
        size = (crop, crop)
        self.crop = K.RandomCrop(size) if active.random_crop else K.CenterCrop(size)
        self.jitter = ColorJitter(*active.jitter) if active.jitter is not None else nn.Identity()
        self.noise = K.RandomGaussianNoise(std=noise_std, p=0.5) if active.noise else nn.Identity()
        self.normalize = Normalize(torch.tensor(IMAGENET_MEAN), torch.tensor(IMAGENET_STD))

    @torch.no_grad()
    def forward(self, frames: Tensor) -> Tensor:
        if frames.ndim != 4 or frames.shape[1] != 3:
            raise ValueError(
                f"FrameTransform: expected frames (N, 3, H, W), got {tuple(frames.shape)}"
            )
        x = frames.float() / 255.0 if frames.dtype == torch.uint8 else frames.float()
        if min(x.shape[-2:]) != self.image_size:
            x = resize(x, self.image_size, side="short", antialias=True)
        x = self.crop(x)
        x = self.jitter(x)
        x = self.noise(x).clamp(0.0, 1.0)
        return self.normalize(x)
