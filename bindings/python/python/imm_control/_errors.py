"""The exception hierarchy of imm_control, mirroring the Rust error enums.

::

    ImmError
    +-- RiccatiError (also numpy.linalg.LinAlgError, hence ValueError, as scipy raises)
    |   +-- ImaginaryAxisError         Hamiltonian eigenvalues on/near the imaginary axis
    |   +-- StableCountError           not exactly n stable Hamiltonian eigenvalues
    |   +-- SingularX1Error            the basis block X1 is singular
    |   +-- NotConvergedError          the QR / eigenvalue iteration did not converge
    |   +-- NotStabilizingError        A - S X is not Hurwitz
    |   +-- NotPositiveDefiniteError   X not positive (semi)definite (H-infinity: rho <= rho*)
    |   +-- ResidualTooLargeError      the relative residual is above tolerance
    |   +-- RhoNotBracketedError       min_rho could not bracket rho*
    |   +-- NonFiniteError             NaN/inf input or overflow
    |   +-- MagnitudeError             entries too large to solve safely
    |   +-- NotSymmetricError          q, r or s not symmetric
    |   +-- RNotPositiveDefiniteError  r not positive definite (H-infinity: r <= 0)
    |   +-- SingularRError             r not invertible
    |   +-- InvalidRhoError            rho or rtol out of range
    +-- ParameterError (also ValueError)   an invalid plant parameter; ``.field`` names it
    +-- DesignError (also ValueError)      an invalid controller design; ``.field`` names it
    +-- ScenarioError (also ValueError)    an invalid scenario; ``.field`` names it when known
    +-- SweepError (also ValueError)       an invalid sweep range or parameter name
    +-- SimulationError                    a run that could not complete
    +-- McapError (also OSError)           the MCAP log could not be written

Every ``RiccatiError`` has ``.kind``, the name of the Rust error variant.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "ImmError",
    "RiccatiError",
    "ImaginaryAxisError",
    "StableCountError",
    "SingularX1Error",
    "NotConvergedError",
    "NotStabilizingError",
    "NotPositiveDefiniteError",
    "ResidualTooLargeError",
    "RhoNotBracketedError",
    "NonFiniteError",
    "MagnitudeError",
    "NotSymmetricError",
    "RNotPositiveDefiniteError",
    "SingularRError",
    "InvalidRhoError",
    "ParameterError",
    "DesignError",
    "ScenarioError",
    "SweepError",
    "SimulationError",
    "McapError",
]


class ImmError(Exception):
    """Base class of every error raised by imm_control."""

    field: str = ""
    kind: str = ""


class RiccatiError(ImmError, np.linalg.LinAlgError):
    """A Riccati equation could not be solved to a verified stabilising solution."""


class ImaginaryAxisError(RiccatiError):
    """The Hamiltonian has eigenvalues on or near the imaginary axis: no stabilising X."""


class StableCountError(RiccatiError):
    """The Hamiltonian does not have exactly n stable eigenvalues."""


class SingularX1Error(RiccatiError):
    """The upper block X1 of the stable invariant subspace is (numerically) singular."""


class NotConvergedError(RiccatiError):
    """An eigenvalue iteration did not converge."""


class NotStabilizingError(RiccatiError):
    """The candidate X does not make A - S X Hurwitz."""


class NotPositiveDefiniteError(RiccatiError):
    """X is not positive (semi)definite; for eq. (25): rho is at or below rho*."""


class ResidualTooLargeError(RiccatiError):
    """The relative residual of the candidate X is above tolerance."""


class RhoNotBracketedError(RiccatiError):
    """min_rho found no feasible rho, or every rho was feasible."""


class NonFiniteError(RiccatiError):
    """An input contains NaN or infinity, or an intermediate quantity overflowed."""


class MagnitudeError(RiccatiError):
    """An input entry is too large in magnitude to be solved safely."""


class NotSymmetricError(RiccatiError):
    """q, r or s is not symmetric."""


class RNotPositiveDefiniteError(RiccatiError):
    """r is not (symmetric) positive definite where it has to be."""


class SingularRError(RiccatiError):
    """r is singular."""


class InvalidRhoError(RiccatiError):
    """rho (or a tolerance of min_rho) is out of range."""


class ParameterError(ImmError, ValueError):
    """An invalid plant parameter; ``field`` is its name (e.g. ``"kv"``)."""


class DesignError(ImmError, ValueError):
    """An invalid controller design; ``field`` names the design argument."""


class ScenarioError(ImmError, ValueError):
    """An invalid scenario (file or dict); ``field`` names the field when known."""


class SweepError(ImmError, ValueError):
    """An invalid sweep (range, parameter name, sample count)."""


class SimulationError(ImmError):
    """A simulation run could not complete."""


class McapError(ImmError, OSError):
    """The MCAP log could not be written."""
