"""Exception hierarchy of pfep-graph.

The CLI maps these to exit codes: :class:`InputError` (and subclasses) -> 2,
:class:`EstimationError` (ill-posed or not converged) -> 1.
"""
from __future__ import annotations


class PfepError(Exception):
    """Base class of the package's own errors."""


class InputError(PfepError, ValueError):
    """Bad user input: a file, a field or an option. Exit code 2."""


class DataFileError(InputError):
    """A data file is missing, malformed or fails validation."""


class CaseError(InputError):
    """A named case or a case file is invalid."""


class MissionError(InputError):
    """A mission file (or a bundled mission's name) is invalid."""


class EstimationError(PfepError):
    """An estimation could not be carried out. Exit code 1."""


class IllPosedError(EstimationError):
    """The estimation problem is singular or unobservable.

    ``names`` lists the error sources or tracking codes involved.
    """

    def __init__(self, message: str, names=()):
        super().__init__(message)
        self.names = tuple(names)


class ConvergenceError(EstimationError):
    """An iterative estimation did not converge."""


class EditingError(EstimationError):
    """Data editing removed more than the stated fraction of a station's data or of all
    data: the fit describes what is left, not the flight."""
