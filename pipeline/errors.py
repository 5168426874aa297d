"""The project's exceptions: one small hierarchy, all derived from :class:`PipelineError`.

Backend exceptions (cdd, scipy, fcl, trimesh) are re-raised as one of these with ``from``, so a
caller needs to catch only :class:`PipelineError`. The CLI prints the message of any
:class:`PipelineError` without a traceback and exits non-zero.
"""

from __future__ import annotations

__all__ = [
    "PipelineError",
    "InputError",
    "MeshError",
    "ConfigError",
    "InfeasibleError",
    "UnboundedError",
    "ProjectionError",
    "BackendError",
    "DependencyError",
    "GeometryWarning",
]


class PipelineError(Exception):
    """Base class of every error the project raises on purpose."""


class InputError(PipelineError, ValueError):
    """An argument has the wrong shape, type or value. The message names the argument."""


class MeshError(PipelineError):
    """A mesh file cannot be read or used. The message names the file and the problem."""


class ConfigError(PipelineError):
    """A configuration file or field is invalid. The message names the file and the field."""


class InfeasibleError(PipelineError):
    """A problem that needs a nonempty set got an empty one."""


class UnboundedError(PipelineError):
    """A problem that needs a bounded set (or a bounded LP) got an unbounded one."""


class ProjectionError(PipelineError):
    """A projection method cannot give the exact image for this input (the message says why)."""


class BackendError(PipelineError):
    """A numerical backend (HiGHS, cddlib, FCL) failed; the original exception is chained."""


class DependencyError(PipelineError):
    """An optional dependency (an extra such as ``pipeline[sim]``) is not installed; the message
    says how to install it."""


class GeometryWarning(UserWarning):
    """A geometric choice the program made for the user (another insertion axis than the
    default, for example); the CLI prints it as one line."""
