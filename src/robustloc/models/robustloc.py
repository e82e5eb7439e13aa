"""RobustLoc (AAAI 2023): multi-view pose regression with neural graph diffusion.

Pipeline for a window of N frames: ResNet stages per frame; a feature-map diffusion block over
the N x h x w nodes of the stage-4 map (or stage 3, or both); global average pooling; cascaded
vector diffusion blocks over the N embeddings; pose decoders at levels "3", "4" and "L".

Rows of the paper's ablation table (all other arguments at their defaults):

============================  ==================================================================
base model                    feature_graph=False, vector_graph=False, diffusion=False,
                              branched_decoder=False, multi_level=False
+ feature map graph           as above with feature_graph=True
+ vector embedding graph      ... and vector_graph=True
+ diffusion                   ... and diffusion=True
+ branched decoder            ... and branched_decoder=True
+ multi-level decoding        ... and multi_level=True (= the defaults, the paper's model)
diffusion at stage 3 / 3,4 / 4  diffusion_stage="stage3" / "stage34" / "stage4"
multi-layer concatenation     multi_level=False, multi_layer_concat=True
============================  ==================================================================

``flavor`` picks the network: ``"paper"`` follows the paper's equations; ``"reference"`` is the
authors' released code (github sijieaaa/RobustLoc, ``network/robustloc.py``, ``vvit.py``,
``gatt.py``), which produced the paper's published numbers. They differ in seven operations:

1. feature-map f_cross: ``reference`` applies a ReLU to the concatenated heads;
2. feature-map f_self: ``reference`` is Linear(C, C/2), ReLU, Linear(C/2, C), ReLU (``paper``:
   Linear(C, C), ReLU, Linear(C, C));
3. ``reference`` applies a ReLU to the (diffused) stage-4 map before pooling it;
4. vector f_cross: ``reference`` applies LayerNorm then ReLU to the concatenated heads;
5. vector f_self: ``reference`` is Linear, LayerNorm, ReLU (``paper``: Linear, ReLU, Linear);
6. vector blocks: ``reference`` has one LayerNorm per block, before the cross step only;
7. decoders: ``reference`` decodes levels "3" and "4" with one linear layer, and the branched
   "L" decoder's translation reads only h_d, its rotation only h_r (block-diagonal W);

and ``reference`` initialises the per-head attention layers as the authors do (xavier, gain
about sqrt 2). Defaults (8 heads, 3 vector blocks, decoder width 128, euler with one step of 1,
t0 = 0, t1 = 1, t2 = 2, no attention scaling) are the authors' in both. Every switch below works
in both flavours; the authors' code has only the model of the last row of the ablation table
with ``diffusion_stage="stage4"``, the complete graph and ``rotation="logq"``, so stage-3
diffusion, the grid and self-cross graphs, other rotations, ``multi_layer_concat``, other
solvers and the ablation rows apply the reference blocks in a way that has no counterpart
there. ``robustloc.models.load_reference_state_dict`` loads the authors' checkpoints into a
``reference`` network.

``graph`` picks the attention graph of both the feature-map and the vector stage
(complete / grid / self_cross), ``rotation`` the rotation representation (logq / quat / matrix /
lie). With ``diffusion_stage="stage3"`` the diffused stage-3 map is what stage 4 reads and what
the level-3 decoder pools.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from robustloc.geometry import get_rotation_representation
from robustloc.models.backbone import MIN_IMAGE_SIZE, ResNetBackbone
from robustloc.models.decoder import LEVELS, MultiLevelDecoder
from robustloc.models.diffusion import FLAVORS, FeatureMapDiffusion, ODEOptions, VectorDiffusion
from robustloc.models.graphs import GRAPHS

DIFFUSION_STAGES = {"stage3": (3,), "stage4": (4,), "stage34": (3, 4)}


class RobustLoc(nn.Module):
    """``forward(images (B, N, 3, H, W)) -> {level: (B, N, 3 + d)}`` for levels "3", "4", "L"
    (only "L" without ``multi_level``); columns 0:3 are the normalised translation, 3: the
    rotation encoded by ``self.rotation`` (d = ``self.rotation.dim``). ``self.output_level``
    ("L") is the key of the final prediction. Any N >= 1 and any input size work.

    Split for shared-trunk evaluation: ``trunk(frames (M, 3, H, W))`` runs every per-frame
    stage, up to the first feature-map diffusion: the stage-3 map ``(M, C3, h3, w3)`` when stage
    3 is diffused (``stage3``/``stage34``), else the pair (pooled stage-3 map ``(M, C3)``,
    stage-4 map ``(M, C4, h4, w4)``). ``head`` takes those features with leading ``(B, N)`` and
    runs the rest; ``forward`` is defined by the two, so the split is exact.
    """

    output_level = "L"

    def __init__(
        self,
        backbone: str = "resnet34",
        weights: str = "none",
        rotation: str = "logq",
        graph: str = "complete",
        diffusion_stage: str = "stage4",
        feature_graph: bool = True,
        vector_graph: bool = True,
        diffusion: bool = True,
        branched_decoder: bool = True,
        multi_level: bool = True,
        multi_layer_concat: bool = False,
        heads: int = 8,
        vector_blocks: int = 3,
        ode_method: str = "euler",
        ode_step: float = 1.0,
        ode_rtol: float = 1e-3,
        ode_atol: float = 1e-4,
        adjoint: bool = False,
        t0: float = 0.0,
        t1: float = 1.0,
        t2: float = 2.0,
        scaled_attention: bool = False,
        decoder_hidden: int = 128,
        flavor: str = "paper",
    ) -> None:
        super().__init__()
        if flavor not in FLAVORS:
            raise ValueError(f"flavor: unknown '{flavor}', expected one of {FLAVORS}")
        if graph not in GRAPHS:
            raise ValueError(f"graph: unknown name '{graph}', expected one of {GRAPHS}")
        if diffusion_stage not in DIFFUSION_STAGES:
            raise ValueError(
                f"diffusion_stage: unknown '{diffusion_stage}', expected one of "
                f"{tuple(DIFFUSION_STAGES)}"
            )
        self.flavor = flavor
        self.rotation = get_rotation_representation(rotation)
        self.backbone = ResNetBackbone(backbone, weights)
        ode = ODEOptions(ode_method, ode_step, ode_rtol, ode_atol, adjoint, t0, t1, t2)
        stages = DIFFUSION_STAGES[diffusion_stage]
        channels = self.backbone.channels
        self.map_diffusion = nn.ModuleDict(
            {
                str(k): FeatureMapDiffusion(
                    channels[k], heads, graph, diffusion, ode, scaled_attention, flavor
                )
                for k in (stages if feature_graph else ())
            }
        )
        self.vector_diffusion = (
            VectorDiffusion(
                channels[4], vector_blocks, heads, graph, diffusion, ode, scaled_attention, flavor
            )
            if vector_graph
            else None
        )
        self.decoder = MultiLevelDecoder(
            {"3": channels[3], "4": channels[4], "L": channels[4]},
            self.rotation.dim,
            LEVELS if multi_level else ("L",),
            branched_decoder,
            multi_layer_concat,
            decoder_hidden,
            flavor,
        )

    @property
    def min_image_size(self) -> int:
        """The shortest image side (px) this configuration is meaningful at: one stage-3 cell
        (16 px, the level-3 decoder's map) at least; the grid and self-cross graphs need a
        diffused map of at least 2 x 2 (48 px at stage 4, stride 32; 24 px at stage 3, stride
        16). Below 16 px the trunk's maps are mostly padding."""
        restricted = [int(k) for k, m in self.map_diffusion.items() if m.block.graph != "complete"]
        return max([MIN_IMAGE_SIZE] + [{3: 24, 4: 48}[k] for k in restricted])

    def trunk(self, frames: torch.Tensor) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        """Every per-frame stage, up to the first feature-map diffusion.

        With a diffused stage-3 map: the stage-3 map (M, C3, h3, w3). Otherwise (stage4, or no
        feature graph): (pooled stage-3 map (M, C3), stage-4 map (M, C4, h4, w4)), the pooled map
        being what the level-3 decoder reads."""
        if frames.dim() != 4:
            raise ValueError(f"trunk: frames (M, 3, H, W) expected, got {tuple(frames.shape)}")
        m3 = self.backbone.run(frames, 0, 3)
        if "3" in self.map_diffusion:
            return m3
        return m3.mean(dim=(-2, -1)), self.backbone.run(m3, 4, 4)

    def _diffuse(self, stage: int, maps: torch.Tensor, b: int, n: int) -> torch.Tensor:
        if str(stage) not in self.map_diffusion:
            return maps
        return self.map_diffusion[str(stage)](maps.unflatten(0, (b, n))).flatten(0, 1)

    def head(
        self, features: torch.Tensor | tuple[torch.Tensor, torch.Tensor]
    ) -> dict[str, torch.Tensor]:
        """Trunk features with leading (B, N) -> {level: (B, N, 3 + d)}."""
        if isinstance(features, tuple):
            pooled3, m4 = features
            b, n = m4.shape[:2]
            m4 = m4.flatten(0, 1)
        else:
            b, n = features.shape[:2]
            m3 = self._diffuse(3, features.flatten(0, 1), b, n)
            pooled3 = m3.mean(dim=(-2, -1)).unflatten(0, (b, n))
            m4 = self.backbone.run(m3, 4, 4)
        m4 = self._diffuse(4, m4, b, n)
        if self.flavor == "reference":
            m4 = F.relu(m4)
        pooled4 = m4.mean(dim=(-2, -1)).unflatten(0, (b, n))
        embedding = self.vector_diffusion(pooled4) if self.vector_diffusion is not None else pooled4
        return self.decoder({"3": pooled3, "4": pooled4, "L": embedding})

    def forward(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        if images.dim() != 5 or images.shape[2] != 3:
            raise ValueError(
                f"RobustLoc: images (B, N, 3, H, W) expected, got {tuple(images.shape)}"
            )
        b, n = images.shape[:2]
        features = self.trunk(images.flatten(0, 1))
        if isinstance(features, tuple):
            return self.head(tuple(f.unflatten(0, (b, n)) for f in features))
        return self.head(features.unflatten(0, (b, n)))
