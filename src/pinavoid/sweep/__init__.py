"""Sweeps: every method on many random scenes, on one machine or a Dask cluster (docs/sweeps.md).

::

    from pinavoid.sweep import load_spec, run_sweep

    result = run_sweep(load_spec("my_sweep.toml"), "out", workers=2)
    print(result.summary, result.scenes_per_s)

The names are resolved on first use (PEP 562), so ``import pinavoid.sweep`` loads neither
Pinocchio nor pyarrow, Dask or matplotlib.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._lazy import lazy_attributes

#: public name -> submodule that defines it (resolved lazily)
_LAZY: dict[str, str] = {
    # shared types
    "COLUMNS": "types",
    "ResultRow": "types",
    "RunRecord": "types",
    "Scene": "types",
    # spec, scenes, methods, one scene's job (S1)
    "SweepSpec": "spec",
    "load_spec": "spec",
    "parse_spec": "spec",
    "make_scene": "scenes",
    "METHOD_NAMES": "methods",
    "get_method": "methods",
    "run_scene": "job",
    # engines, storage, aggregation, orchestration
    "ENGINES": "engines",
    "Engine": "engines",
    "get_engine": "engines",
    "SweepStore": "store",
    "read_table": "store",
    "summarize": "aggregate",
    "wilson_interval": "aggregate",
    "write_figures": "aggregate",
    "SweepProgress": "run",
    "SweepResult": "run",
    "SingleSceneResult": "run",
    "run_single": "run",
    "run_sweep": "run",
}

__all__ = [
    "COLUMNS",
    "ENGINES",
    "METHOD_NAMES",
    "Engine",
    "ResultRow",
    "RunRecord",
    "Scene",
    "SingleSceneResult",
    "SweepProgress",
    "SweepResult",
    "SweepSpec",
    "SweepStore",
    "get_engine",
    "get_method",
    "load_spec",
    "make_scene",
    "parse_spec",
    "read_table",
    "run_scene",
    "run_single",
    "run_sweep",
    "summarize",
    "wilson_interval",
    "write_figures",
]


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals())


if TYPE_CHECKING:  # pragma: no cover - for type checkers and IDEs only
    from .aggregate import summarize, wilson_interval, write_figures
    from .engines import ENGINES, Engine, get_engine
    from .job import run_scene
    from .methods import METHOD_NAMES, get_method
    from .run import SingleSceneResult, SweepProgress, SweepResult, run_single, run_sweep
    from .scenes import make_scene
    from .spec import SweepSpec, load_spec, parse_spec
    from .store import SweepStore, read_table
    from .types import COLUMNS, ResultRow, RunRecord, Scene
