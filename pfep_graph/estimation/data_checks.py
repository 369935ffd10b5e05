"""Rules that keep a reconstruction's data from misleading (issue 10 item 6).

* A measurement present twice (same station, observable and time) would count twice and shrink
  the stated uncertainty: :func:`check_no_duplicates` refuses it.
* Editing that removes more than :data:`MAX_EDITED_FRACTION_STATION` of one station's
  measurements or :data:`MAX_EDITED_FRACTION_ALL` of all is a failure, not a converged fit:
  :func:`check_edited_fraction`.

May import: base, data.
"""
from __future__ import annotations

import numpy as np

from ..data.flight import Flight, duplicate_message, duplicate_radar
from ..errors import EditingError, InputError

MAX_EDITED_FRACTION_STATION = 0.25   # editing more of one station's measurements is a failure
MAX_EDITED_FRACTION_ALL = 0.10       # ... or more of all measurements


def check_no_duplicates(flight: Flight) -> None:
    """InputError naming the first measurement the flight holds twice."""
    dup = duplicate_radar(flight.radar_t_s, flight.radar_station, flight.radar_kind)
    if dup is not None:
        raise InputError("flight: " + duplicate_message(flight.radar_t_s, flight.radar_station,
                                                        flight.radar_kind, dup, "keep one of each"))


def check_edited_fraction(flight: Flight, used, edit_sigma) -> None:
    """EditingError when editing removed more than MAX_EDITED_FRACTION_STATION
    of one station's measurements or MAX_EDITED_FRACTION_ALL of all: a fit of
    what is left is not a reconstruction of the flight (a bad station, a wrong
    model or wrong sigmas)."""
    used = np.asarray(used, dtype=bool)
    if used.size == 0:
        return
    frac = 1.0 - used.mean()
    if frac > MAX_EDITED_FRACTION_ALL:
        raise EditingError(f"editing beyond {edit_sigma:g} sigma removed {100 * frac:.1f} % of all "
                           f"{used.size} radar measurements (more than {100 * MAX_EDITED_FRACTION_ALL:.0f} %): "
                           "the model or the radar sigmas do not fit the data; check the case "
                           "(missing biases?) and the flight's /radar/sigma, or --edit-sigma 0")
    for num in np.unique(flight.radar_station):
        at = flight.radar_station == num
        f_st = 1.0 - used[at].mean()
        if f_st > MAX_EDITED_FRACTION_STATION:
            raise EditingError(f"editing beyond {edit_sigma:g} sigma removed {100 * f_st:.1f} % of station "
                               f"{int(num)}'s {int(at.sum())} radar measurements (more than "
                               f"{100 * MAX_EDITED_FRACTION_STATION:.0f} % of one station): that station's "
                               "data or its model is wrong; check its biases, location and clock, or "
                               "leave it out of the flight")
