"""pinavoid: obstacle- and singularity-avoiding redundancy resolution on Pinocchio and Coal."""

from .errors import (
    ConfigurationError,
    CoreUnavailable,
    FrameNotFound,
    InvalidInput,
    OutputError,
    PinavoidError,
    RobotNotFound,
    RunFileError,
    ScenarioError,
    URDFError,
    ViewerError,
)
from .robot import (
    KNOWN_ARMS,
    LinkCapsule,
    Robot,
    fit_capsule,
    known_robots,
    load_robot,
    shipped_robots,
)

__version__ = "0.1.0"

__all__ = [
    "KNOWN_ARMS",
    "ConfigurationError",
    "CoreUnavailable",
    "FrameNotFound",
    "InvalidInput",
    "LinkCapsule",
    "OutputError",
    "PinavoidError",
    "Robot",
    "RobotNotFound",
    "RunFileError",
    "ScenarioError",
    "URDFError",
    "ViewerError",
    "__version__",
    "fit_capsule",
    "known_robots",
    "load_robot",
    "shipped_robots",
]
