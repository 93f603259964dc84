"""Visualisation of recorded runs.

* :mod:`pinavoid.viz.meshcat_play`: the run as a Meshcat animation, live (:func:`play`)
  or as a self-contained HTML page (:func:`save_html`).
* :mod:`pinavoid.viz.figures`: paper-style matplotlib figures (needs the ``plot`` extra).

Names are imported on first use, so importing one submodule does not load the other's
dependencies.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "PlaybackScene",
    "RecordingWindow",
    "build_animation",
    "build_scene",
    "play",
    "save_html",
    "stop_servers",
]

_LAZY = {name: "meshcat_play" for name in __all__}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
