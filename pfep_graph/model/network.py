"""A tracking network: ground stations with their error models.

A :class:`TrackingStation` is one ground tracker of a mission (docs/schemas.md, "Mission
file"): a short string identifier (``CNV-FPS16``), a name, its catalogue position, and per
observable a random (white-noise) sigma and a bias sigma, its location sigmas (north, east,
up), its clock (time-tag) sigma, its elevation mask and maximum range. Inside the estimators
a station also has a ``number``: for the report's mission ``tr-da1569`` the Appendix A
station digit. The
number (10, 11, ... in file order for any other mission, the numbering of flight files
for stations beyond the report's nine) only builds the internal tracking code ``100 * number + error type`` (the Appendix A
code for ``tr-da1569``, kept there as the alias of the station's parameter); a parameter is
keyed ``(station id, kind)``.

The attributes a Table 5-2 radar (:class:`pfep_graph.data.report_tables.Station`) has are
kept (``number``, ``name``, ``radar``, ``label``, ``lat_rad``, ``lon_rad``, ``h_m``,
``max_range_m``, ``bias_sigma(error_type)``), so the schedule and the linearisation take
either.
"""
from __future__ import annotations

from dataclasses import dataclass

from ..data.report_tables import DEFAULT_CLOCK_SIGMA_S, ERROR_TYPES
from ..physics.observables import KINDS

# observables a ground station of a mission file may measure (the tracking model's own
# kinds, physics/observables.py); GNSS fixes are not a station's (a mission's GNSS receivers, model/gnss.py)
STATION_KINDS = ("range", "range_rate", "azimuth", "elevation")
LOCATION_KINDS = ("latitude", "longitude", "altitude")   # error types 07, 08, 09
TYPE_OF_NAME = {v: k for k, v in ERROR_TYPES.items()}


@dataclass(frozen=True)
class TrackingStation:
    """One ground tracker of a mission (SI inside; see the module docstring).

    ``random_sigmas`` and ``bias_sigma_by_kind`` are tuples of (kind, sigma) pairs in the
    order of :data:`STATION_KINDS`; a kind the station does not measure is absent.
    ``elevation_mask_deg`` None means the case's mask applies.
    """

    number: int
    id: str
    name: str
    radar: str
    lat_rad: float
    lon_rad: float
    h_m: float
    random_sigmas: tuple
    bias_sigma_by_kind: tuple
    loc_north_m: float
    loc_east_m: float
    loc_up_m: float
    clock_sigma_s: float
    max_range_m: float
    elevation_mask_deg: float | None = None
    label_text: str = ""

    @property
    def label(self) -> str:
        """How tables and printouts name the station."""
        return self.label_text or self.id

    @property
    def kinds(self) -> tuple:
        """The observables this station measures, in :data:`STATION_KINDS` order."""
        return tuple(k for k, _ in self.random_sigmas)

    @property
    def ident(self) -> str:
        """The station's identifier (the name flight files and the simulator use)."""
        return self.id

    @property
    def observables(self) -> tuple:
        """The observables this station reports (what the schedule asks a station)."""
        return self.kinds

    def random_sigma(self, kind: str) -> float:
        """White-noise sigma (SI) of an observable of this station."""
        for k, s in self.random_sigmas:
            if k == kind:
                return s
        raise ValueError(f"station {self.id} does not measure {kind!r}; it measures "
                         f"{', '.join(self.kinds) or 'nothing'}")

    def bias_sigma(self, error_type: int) -> float:
        """Prior sigma (SI) of the tracking bias of this type (Appendix A error type)."""
        loc = {7: self.loc_north_m, 8: self.loc_east_m, 9: self.loc_up_m, 10: self.clock_sigma_s}
        if error_type in loc:
            return loc[error_type]
        name = ERROR_TYPES.get(error_type)
        for k, s in self.bias_sigma_by_kind:
            if k == name:
                return s
        raise KeyError(f"station {self.id} has no bias sigma for error type {error_type:02d} "
                       f"({name or '?'}); give it in the mission file's [station.observables]")

    def error_types(self) -> tuple:
        """Error types with a nonzero prior sigma (the biases a case may estimate)."""
        out = [KINDS[k][0] for k, s in self.bias_sigma_by_kind if s > 0.0]
        out += [t for t in (7, 8, 9, 10) if self.bias_sigma(t) > 0.0]
        return tuple(sorted(out))


def from_table_5_2(st, station_id: str) -> TrackingStation:
    """A Table 5-2 radar as a mission station (the same numbers, bit for bit)."""
    return TrackingStation(
        number=st.number, id=station_id, name=st.name, radar=st.radar, lat_rad=st.lat_rad,
        lon_rad=st.lon_rad, h_m=st.h_m,
        random_sigmas=(("range", st.random_range_m), ("azimuth", st.random_az_rad),
                      ("elevation", st.random_el_rad)),
        bias_sigma_by_kind=(("range", st.bias_range_m), ("azimuth", st.bias_az_rad),
                            ("elevation", st.bias_el_rad)),
        loc_north_m=st.loc_north_m, loc_east_m=st.loc_east_m, loc_up_m=st.loc_up_m,
        clock_sigma_s=DEFAULT_CLOCK_SIGMA_S, max_range_m=st.max_range_m,
        elevation_mask_deg=None, label_text=st.label)
