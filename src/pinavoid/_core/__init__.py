"""The compiled avoidance step (C++ on Pinocchio and Coal; see README.md in this folder).

Importing this package checks that the Pinocchio installed now is the one the extension was
built against (the pip wheels' libraries carry no version in their names, so a mismatch would
otherwise fail later with an obscure ``TypeError``) and raises
:class:`~pinavoid.errors.CoreUnavailable` if not, or if the extension is missing.
"""

from __future__ import annotations

import pinocchio as pin

from ..errors import CoreUnavailable

try:
    from ._build import PIN_VERSION as BUILT_PIN_VERSION
except ImportError as exc:  # a source tree without a build (e.g. PYTHONPATH=src)
    raise CoreUnavailable("the extension is not built (install with `pip install .`)") from exc

if pin.__version__ != BUILT_PIN_VERSION:
    raise CoreUnavailable(
        f"built against pin {BUILT_PIN_VERSION} but pin {pin.__version__} is installed; "
        f"install pin=={BUILT_PIN_VERSION} or rebuild pinavoid",
        built_against=BUILT_PIN_VERSION,
        runtime=pin.__version__,
    )

try:
    from ._ext import DIAG_SIZE, Core
except ImportError as exc:
    raise CoreUnavailable(f"the extension cannot be loaded: {exc}") from exc

__all__ = ["BUILT_PIN_VERSION", "DIAG_SIZE", "Core"]
