"""GNNMapNet (Xue, Wu, Wang, Xu, Tang & Shi, "Learning multi-view camera relocalization with
graph neural networks", CVPR 2020): message passing between the feature maps of a window.

Network for a window of N frames: ResNet trunk per frame up to stage 4 and a 1x1 convolution to
``hidden`` channels: the node maps ``x_i^0``. ``layers`` rounds of message passing over the
complete graph of the window: the message from node j to node i is
``m_ij = ReLU(conv3x3([x_i, x_j]))``; node i aggregates the mean of its incoming messages and
updates ``x_i <- x_i + ReLU(conv3x3([x_i, mean_j m_ij]))``. Every round's maps are pooled and
concatenated (the paper's multi-layer concatenation) and a linear layer regresses each node's
pose. The message and update convolutions are shared by all nodes and edges, so the network is
equivariant to the order of the frames; a window of one frame receives no message.

Choices the paper leaves open or that differ here: a complete graph without the paper's edge
pruning; mean aggregation; residual updates; ``hidden`` = 256 channels and 2 rounds by default;
ResNet trunks of RobustLoc (the paper uses ResNet-34 too); the loss is the learned absolute plus
relative weighting of MapNet (``loss=gnnmapnet``) over consecutive frames of a window.
"""

from __future__ import annotations

import torch
from torch import nn

from robustloc.geometry import get_rotation_representation
from robustloc.models.backbone import MIN_IMAGE_SIZE, ResNetBackbone
from robustloc.models.baselines.common import check_frames, check_window


class MessagePassing(nn.Module):
    """One round over the complete graph of each window: ``x (B, N, D, h, w) -> (B, N, D, h, w)``.
    """

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.message = nn.Sequential(nn.Conv2d(2 * channels, channels, 3, padding=1), nn.ReLU())
        self.update = nn.Sequential(nn.Conv2d(2 * channels, channels, 3, padding=1), nn.ReLU())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n = x.shape[:2]
        if n == 1:
            aggregated = torch.zeros_like(x)
        else:
            receiver = x.unsqueeze(2).expand(b, n, n, *x.shape[2:])
            sender = x.unsqueeze(1).expand(b, n, n, *x.shape[2:])
            pairs = torch.cat([receiver, sender], dim=3).flatten(0, 2)
            messages = self.message(pairs).unflatten(0, (b, n, n))
            off_diagonal = ~torch.eye(n, dtype=torch.bool, device=x.device)
            weights = off_diagonal.to(x.dtype).view(1, n, n, 1, 1, 1) / (n - 1)
            aggregated = (messages * weights).sum(dim=2)
        update = self.update(torch.cat([x, aggregated], dim=2).flatten(0, 1))
        return x + update.unflatten(0, (b, n))


class GNNMapNet(nn.Module):
    """``forward(images (B, N, 3, H, W)) -> {"L": (B, N, 3 + d)}``; any N >= 1.

    Trunk/head split: ``trunk(frames (M, 3, H, W)) -> (M, hidden, h4, w4)`` (the node maps,
    per frame); ``head`` runs the message passing and the regression on ``(B, N, hidden, h4,
    w4)``; ``forward`` is defined by the two.
    """

    output_level = "L"
    #: The shortest image side (px) it takes (the trunk's).
    min_image_size = MIN_IMAGE_SIZE

    def __init__(
        self,
        backbone: str = "resnet34",
        weights: str = "none",
        rotation: str = "logq",
        hidden: int = 256,
        layers: int = 2,
    ) -> None:
        super().__init__()
        if layers < 1:
            raise ValueError(f"gnnmapnet: layers must be >= 1, got {layers}")
        self.rotation = get_rotation_representation(rotation)
        self.backbone = ResNetBackbone(backbone, weights)
        self.reduce = nn.Conv2d(self.backbone.channels[4], hidden, 1)
        self.rounds = nn.ModuleList(MessagePassing(hidden) for _ in range(layers))
        self.fc = nn.Linear(hidden * (layers + 1), 3 + self.rotation.dim)

    def trunk(self, frames: torch.Tensor) -> torch.Tensor:
        check_frames(frames, "GNNMapNet")
        return self.reduce(self.backbone.run(frames, 0, 4))

    def head(self, features: torch.Tensor) -> dict[str, torch.Tensor]:
        x = features
        pooled = [x.mean(dim=(-2, -1))]
        for layer in self.rounds:
            x = layer(x)
            pooled.append(x.mean(dim=(-2, -1)))
        return {self.output_level: self.fc(torch.cat(pooled, dim=-1))}

    def forward(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        b, n = check_window(images, "GNNMapNet")
        return self.head(self.trunk(images.flatten(0, 1)).unflatten(0, (b, n)))
