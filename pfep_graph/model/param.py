"""The parameter type of the estimators' state: a guidance error source or a tracking bias.

Its own module so that the mission and network modules (which build tracking parameters of GNSS
receivers) and :mod:`.parameters` (which builds the case's) share it without an import circle.
"""
from __future__ import annotations

from dataclasses import dataclass

from ..data.report_tables import ERROR_TYPES


@dataclass(frozen=True)
class Param:
    """One bias parameter of the state (guidance error source or tracking bias)."""

    id: int                 # program number (guidance) or Appendix A code (tracking)
    kind: str               # "guidance" or "tracking"
    name: str
    sigma: float            # prior standard deviation, SI
    unit: str
    neglected: bool
    station: int | None = None
    error_type: int | None = None
    station_id: str | None = None

    @property
    def key(self):
        """(station id, kind) of a tracking bias (the Appendix A code is its alias for the
        report's mission); the program number of a guidance source."""
        if self.kind == "tracking" and self.station_id is not None:
            return (self.station_id, ERROR_TYPES[self.error_type])
        return self.id

    @property
    def label(self) -> str:
        return str(self.id)
