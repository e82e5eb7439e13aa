"""Attention graphs over the nodes of a window, as boolean masks (True = may attend).

Nodes are the N x h x w feature-map elements of a window of N frames, ordered frame-major:
node ``(i, y, x)`` has index ``(i * h + y) * w + x``. The N vector embeddings of a window are
the same thing with ``h = w = 1``. A mask ``M`` of shape (L, L), L = N h w, lets node ``a``
attend to node ``b`` iff ``M[a, b]``; it is applied as -inf logits (never by multiplying logits),
e.g. through ``F.scaled_dot_product_attention(..., attn_mask=M)``. Every node attends to itself,
so no softmax row is empty.

Graphs (the paper's "Graph Design" paragraph):
- ``complete``: every node attends to every node of the window.
- ``grid``: the window's maps stacked as an N x h x w cube; a node attends to itself and its
  6-neighbourhood (previous/next frame at the same position, up/down, left/right). With
  h = w = 1 this is the 2-neighbourhood over frames (previous and next frame).
- ``self_cross``: two attention passes, first within each image (all nodes of the same frame),
  then across images (all nodes of the other frames, plus the node itself).
"""

from __future__ import annotations

from functools import lru_cache

import torch

GRAPHS = ("complete", "grid", "self_cross")


def _frame_of_node(n: int, h: int, w: int) -> torch.Tensor:
    return torch.arange(n).repeat_interleave(h * w)


def complete_mask(n: int, h: int = 1, w: int = 1) -> torch.Tensor:
    """(L, L) all True."""
    size = n * h * w
    return torch.ones(size, size, dtype=torch.bool)


def grid_mask(n: int, h: int = 1, w: int = 1) -> torch.Tensor:
    """(L, L): a node and its 6-neighbours in the N x h x w cube (Manhattan distance <= 1)."""
    grid = torch.meshgrid(torch.arange(n), torch.arange(h), torch.arange(w), indexing="ij")
    coords = torch.stack(grid, dim=-1).reshape(-1, 3)
    return (coords[:, None, :] - coords[None, :, :]).abs().sum(-1) <= 1


def within_image_mask(n: int, h: int = 1, w: int = 1) -> torch.Tensor:
    """(L, L): nodes of the same frame (block diagonal)."""
    frame = _frame_of_node(n, h, w)
    return frame[:, None] == frame[None, :]


def across_image_mask(n: int, h: int = 1, w: int = 1) -> torch.Tensor:
    """(L, L): nodes of the other frames, and the node itself."""
    frame = _frame_of_node(n, h, w)
    return (frame[:, None] != frame[None, :]) | torch.eye(n * h * w, dtype=torch.bool)


def graph_masks(graph: str, n: int, h: int = 1, w: int = 1) -> tuple[torch.Tensor, ...]:
    """The masks of the attention passes that ``graph`` makes, in order (one, or two for
    ``self_cross``), each (L, L) bool on the CPU."""
    if graph == "complete":
        return (complete_mask(n, h, w),)
    if graph == "grid":
        return (grid_mask(n, h, w),)
    if graph == "self_cross":
        return (within_image_mask(n, h, w), across_image_mask(n, h, w))
    raise ValueError(f"graph: unknown name '{graph}', expected one of {GRAPHS}")


def num_passes(graph: str) -> int:
    """How many attention passes one cross-diffusion evaluation makes on ``graph``."""
    return len(graph_masks(graph, 1))


@lru_cache(maxsize=128)
def attention_masks(
    graph: str, n: int, h: int, w: int, device: torch.device
) -> tuple[torch.Tensor | None, ...]:
    """``graph_masks`` on ``device``, with an all-True mask given as None (no masking needed,
    which lets the attention kernel skip the mask). Cached per shape and device."""
    return tuple(
        None if bool(mask.all()) else mask.to(device) for mask in graph_masks(graph, n, h, w)
    )
