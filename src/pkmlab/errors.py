"""Errors raised by pkmlab. Each names what was wrong, so the CLI can print one line."""


class PkmlabError(Exception):
    """Base class of every error pkmlab raises on purpose."""


class WorkspaceError(PkmlabError, ValueError):
    """A Cartesian point or joint configuration the robot cannot reach (or only at a singularity)."""


class SingularityError(WorkspaceError):
    """A configuration at (or too close to) a kinematic singularity."""


class ConvergenceError(PkmlabError, RuntimeError):
    """An iterative solve (e.g. forward kinematics of a redundant robot) did not converge."""


class ConfigError(PkmlabError, ValueError):
    """A malformed scenario, gains file or parameter value."""


class SafetyStop(PkmlabError, RuntimeError):
    """The closed loop stopped itself: a non-finite measurement or command."""
