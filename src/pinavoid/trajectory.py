"""A recorded run: time series of a simulation, saved to and loaded from ``.npz``.

The file format (``format = "pinavoid-run/1"``) is a NumPy ``.npz`` archive whose arrays
are listed in :data:`SERIES` plus ``meta``: a JSON string with the robot spec, the task,
the obstacles (as :func:`pinavoid.obstacles.obstacle_to_dict`), the solver options and
the summary metrics. Files are written atomically (temporary file, then rename).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import OutputError, RunFileError

__all__ = [
    "FORMAT",
    "MODE_NAMES",
    "SERIES",
    "Trajectory",
    "atomic_write_bytes",
    "atomic_write_text",
]

FORMAT = "pinavoid-run/1"

#: Solver modes recorded per step (``Trajectory.mode``): index -> name.
MODE_NAMES = ("tracking", "avoiding", "safety", "plain")

#: name -> (description, trailing shape as a function of (nq, nv, K)).
SERIES: dict[str, str] = {
    "t": "time [s], shape (N,)",
    "q": "configuration, shape (N, nq)",
    "dq": "joint velocity applied during [t, t + dt), shape (N, nv) [rad/s]",
    "ee": "end-effector position, shape (N, 3) [m]",
    "ee_ref": "end-effector reference position, shape (N, 3) [m]",
    "clearance": "minimum link-obstacle distance, shape (N,) [m] (inf: no obstacle)",
    "link_index": "link of the closest pair (index into robot.capsules), shape (N,); -1: none",
    "obstacle_index": "obstacle of the closest pair, shape (N,); -1: none",
    "point_s": "mark point S (witness on the link), shape (N, 3) [m]; nan: none",
    "point_obstacle": "witness point on the obstacle, shape (N, 3) [m]; nan: none",
    "sigma_min": "smallest singular value of the task Jacobian, shape (N,)",
    "damping": "DLS damping C^2 (eq. 17), shape (N,)",
    "gain_a": "gain a (eq. 13), shape (N,)",
    "gain_b": "gain b (eq. 13), shape (N,)",
    "mode": "solver mode index into MODE_NAMES, shape (N,)",
    "obstacle_pos": "obstacle centres, shape (N, K, 3) [m]",
}


def _atomic_write(path: Path, write) -> None:
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise OutputError(str(path), exc.strerror or str(exc)) from exc
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise OutputError(str(path), exc.strerror or str(exc)) from exc
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically: complete file or none, never a partial one."""
    _atomic_write(Path(path), lambda fh: fh.write(data))


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def _json_default(o: Any):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _finite_json(o: Any):
    """Replace inf/nan floats by strings so that the JSON is strict."""
    if isinstance(o, float) and not math.isfinite(o):
        return "inf" if o > 0 else ("-inf" if o < 0 else "nan")
    if isinstance(o, dict):
        return {k: _finite_json(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite_json(v) for v in o]
    return o


def to_json(obj: Any) -> str:
    """Strict JSON (inf/nan written as strings), numpy-aware."""
    return json.dumps(_finite_json(json.loads(json.dumps(obj, default=_json_default))), indent=2)


@dataclass
class Trajectory:
    """A recorded run.

    Attributes:
        series: the arrays of :data:`SERIES` by name (N samples each).
        meta: JSON-able metadata: ``robot`` (load_robot spec), ``task``, ``obstacles``,
            ``options``, ``scenario``, ``variant``, ``summary``.
    """

    series: dict[str, np.ndarray]
    meta: dict = field(default_factory=dict)

    def __getattr__(self, name: str) -> np.ndarray:
        series = self.__dict__.get("series", {})
        if name in series:
            return series[name]
        raise AttributeError(name)

    def __len__(self) -> int:
        return len(self.series["t"])

    @property
    def duration(self) -> float:
        """Time span of the run [s]."""
        t = self.series["t"]
        return float(t[-1] - t[0]) if len(t) else 0.0

    @property
    def modes(self) -> list[str]:
        """Solver mode of every step, by name."""
        return [MODE_NAMES[int(m)] for m in self.series["mode"]]

    def obstacles(self):
        """Rebuild the run's obstacles."""
        from .obstacles import obstacle_from_dict

        return [obstacle_from_dict(d) for d in self.meta.get("obstacles", [])]

    def robot(self):
        """Reload the run's robot with :func:`pinavoid.load_robot`."""
        from .robot import load_robot

        spec = self.meta.get("robot")
        if not spec:
            raise RunFileError("<trajectory>", "records no robot spec (robot built from models)")
        return load_robot(
            spec["source"],
            ee_frame=spec.get("ee_frame"),
            package_dirs=spec.get("package_dirs"),
            capsules=spec.get("capsules"),
            locked_joints=spec.get("locked_joints"),
        )

    # ------------------------------------------------------------------ io
    def save(self, path: str | os.PathLike) -> Path:
        """Write the run to ``path`` (``.npz``) atomically; returns the path."""
        path = Path(path)
        meta = dict(self.meta, format=FORMAT)
        arrays = {k: np.asarray(v) for k, v in self.series.items()}
        arrays["meta"] = np.array(to_json(meta))

        def write(fh):
            np.savez_compressed(fh, **arrays)

        _atomic_write(path, write)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> Trajectory:
        """Read a run written by :meth:`save`.

        Raises:
            RunFileError: missing, truncated, not an npz, not a pinavoid run, or incomplete.
        """
        path = Path(path)
        if not path.is_file():
            raise RunFileError(str(path), "no such file")
        try:
            is_zip = zipfile.is_zipfile(path)
        except OSError as exc:
            raise RunFileError(str(path), f"cannot be read ({exc.strerror or exc})") from exc
        if not is_zip:
            raise RunFileError(str(path), "not a readable .npz run (not a zip archive)")
        try:
            with np.load(path, allow_pickle=False) as npz:
                files = set(npz.files)
                if "meta" not in files:
                    raise RunFileError(str(path), "not a pinavoid run (no 'meta' entry)")
                meta = json.loads(str(npz["meta"]))
                if not isinstance(meta, dict) or meta.get("format") != FORMAT:
                    got = meta.get("format") if isinstance(meta, dict) else None
                    raise RunFileError(str(path), f"format is {got!r}, expected {FORMAT!r}")
                missing = [k for k in SERIES if k not in files]
                if missing:
                    raise RunFileError(str(path), f"incomplete: missing series {missing}")
                series = {k: np.array(npz[k]) for k in SERIES}
        except RunFileError:
            raise
        except (
            OSError,
            ValueError,
            zipfile.BadZipFile,
            EOFError,
            KeyError,
            json.JSONDecodeError,
        ) as exc:
            raise RunFileError(
                str(path), f"not a readable .npz run ({type(exc).__name__}: {exc})"
            ) from exc
        n = len(series["t"])
        bad = [k for k, v in series.items() if len(v) != n]
        if bad:
            raise RunFileError(str(path), f"series {bad} do not have {n} samples like 't'")
        return cls(series, meta)
