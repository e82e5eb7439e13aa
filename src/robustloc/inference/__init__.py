"""Fast sequence evaluation and streaming inference: each frame's trunk runs once.

- :func:`predict_sequences` / :func:`iter_window_outputs`: every window of an evaluation
  sequence from per-frame trunk features computed once and kept in a bounded cache.
- :class:`SharedTrunk`: the same inside a Lightning ``test_step`` over the window loader.
- :class:`StreamingLocalizer`: frames pushed one at a time, a pose per frame as soon as its
  (causal or centred) window is complete; ``robustloc-stream`` writes a TUM trajectory.

See ``docs/inference.md``. The names are imported on first use, so that the command-line
modules of this package (``robustloc.inference.stream_cli`` ...) answer ``--help`` without
importing torch.
"""

from __future__ import annotations

import importlib
from typing import Any

#: Each public name and the module that defines it.
_MODULES = {
    "FeatureCache": "cache",
    "NonFiniteOutputError": "sequence",
    "SharedTrunk": "sequence",
    "decode_poses": "sequence",
    "iter_window_outputs": "sequence",
    "predict_sequences": "sequence",
    "window_span": "sequence",
    "iter_frames": "sources",
    "iter_image_folder": "sources",
    "iter_video": "sources",
    "WINDOWS": "streaming",
    "LocalizedFrame": "streaming",
    "StreamingLocalizer": "streaming",
    "causal_window_indices": "streaming",
}

__all__ = sorted(_MODULES)


def __getattr__(name: str) -> Any:
    if name not in _MODULES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_MODULES[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_MODULES])
