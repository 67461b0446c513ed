"""Exceptions of the kinematics package: one type per failure kind."""

from __future__ import annotations


class KinematicsError(ValueError):
    """Base of every kinematics failure (bad joint vector, bad transform, failed solve)."""


class IKError(KinematicsError):
    """Inverse kinematics found no joint vector for the target pose."""


class UnreachableError(IKError):
    """The target pose lies outside the workspace (beyond reach, or at a singular boundary)."""


class JointLimitError(IKError):
    """A solution exists near the seed but needs joint angles outside the limits."""


class NoConvergenceError(IKError):
    """The solver stopped (iteration budget, local minimum) without meeting the tolerances."""


class IdentificationError(KinematicsError):
    """Measurements that cannot identify the kinematic model."""


class InsufficientDataError(IdentificationError):
    """Too few poses (or malformed arrays) for the number of parameters to estimate."""


class UnidentifiableError(IdentificationError):
    """The poses do not excite some parameters: the identification Jacobian is rank deficient."""


class MeasurementFileError(KinematicsError):
    """A measurement file that cannot be read (names the file, line and column)."""
