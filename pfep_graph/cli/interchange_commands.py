"""Interchange of flight files: ``tdm-import``, ``tdm-export`` (CCSDS TDM), ``gnss-import``,
``gnss-export`` (GNSS fixes CSV)."""
from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from .common import EXIT_OK, liftoff_utc, out_file, sub


# --- tdm-import --------------------------------------------------------------------------
def add_tdm_import(subs):
    ti = sub(subs, "tdm-import", "put the radar data of a CCSDS TDM into a flight file",
             "pfep-graph tdm-import flight.h5 tracking.tdm --out flight_tdm.h5 --epoch0 "
             "1972-12-07T05:33:00Z\n  pfep-graph tdm-import flight.h5 other.tdm --out flight_tdm.h5 "
             "--station MILA=2    # other.tdm calls the Merritt Island radar MILA")
    ti.add_argument("flight", type=Path, help="flight file with the telemetry (HDF5)")
    ti.add_argument("tdm", type=Path, help="Tracking Data Message (KVN): RANGE, AZEL angles and "
                                           "DOPPLER_INSTANTANEOUS range rate")
    ti.add_argument("--out", type=Path, required=True, help="flight file to write (required)")
    ti.add_argument("--epoch0", default=None, help="UTC of liftoff (default: the flight file's)")
    ti.add_argument("--station", action="append", default=[], metavar="NAME=STATION",
                    help="map a TDM participant to a station, by number (1-9) or identifier (e.g. "
                         "MLA-TPQ18, or one of the flight's own stations) (repeatable); the bundled "
                         "names such as CAPE_KENNEDY_FPS-16 or STATION_1 and the flight's station "
                         "identifiers are known. NAME must be a station of the TDM, and STATION not "
                         "that of another of its stations")
    ti.add_argument("--sigma", action="append", default=[], metavar="KIND=SIGMA",
                    help="random-error sigma (SI: m, rad, m/s) of the imported records of one "
                         "observable, e.g. range_rate=0.02 (repeatable; default Table 5-2, which "
                         "has none for range_rate)")
    ti.add_argument("--append", action="store_true",
                    help="add to the flight's radar data and keep its /truth; without it the radar "
                         "data are replaced and /truth is dropped (it described the replaced data)")
    ti.add_argument("--snap", type=float, default=1e-3,
                    help="largest distance (s) from a record to a telemetry sample (default 0.001)")
    ti.add_argument("--case", default="reconstruction",
                    help="case whose sigma convention sets the random-error sigmas of the imported "
                         "records (from Table 5-2; a TDM carries none; default reconstruction)")
    ti.add_argument("--one-way-range", action="store_true",
                    help="two-way TDM RANGE is already one-way (not halved on reading)")


def cmd_tdm_import(args, progress):
    from ..analysis import tdm_interchange
    from ..data import flight

    out_file(args.out)
    fl = flight.read_file(args.flight)
    epoch0 = liftoff_utc(args.epoch0, fl, args.flight, required=True)
    extra = {}
    for item in args.station:
        name, eq, what = item.rpartition("=")
        if not eq or not name:
            raise InputError(f"--station {item!r}: use NAME=NUMBER or NAME=IDENTIFIER, e.g. MILA=2 "
                             "or MILA=MLA-TPQ18")
        extra[name] = _station_number(fl, what, item)
    sigmas = {}
    for item in args.sigma:
        kind, eq, val = item.partition("=")
        try:
            sigmas[kind] = float(val)
        except ValueError:
            raise InputError(f"--sigma {item!r}: use KIND=SIGMA, e.g. range_rate=0.02 (m/s)") from None
    new = tdm_interchange.flight_with_tdm(fl, args.tdm, epoch0, None, args.snap, args.append,
                                          case=args.case,
                                          two_way_range="one_way" if args.one_way_range else "round_trip",
                                          extra_station_names=extra, sigmas=sigmas)
    flight.write(new, args.out)
    print(f"wrote {args.out}: {new.n_obs} radar measurements from {len(set(new.radar_station.tolist()))} "
          f"stations ({'added to' if args.append else 'replacing'} the flight's)")
    return EXIT_OK


def _station_number(fl, what: str, item: str) -> int:
    """A station number from --station's STATION: a number, or an identifier of the flight's
    stations or of the report's radars."""
    from ..data.report_tables import REPORT_STATION_IDS

    if what.strip().isdigit():
        return int(what)
    for n, ident in list(fl.station_ids.items()) + list(REPORT_STATION_IDS.items()):
        if ident == what:
            return n
    known = sorted(set(fl.station_ids.values()) | set(REPORT_STATION_IDS.values()))
    raise InputError(f"--station {item!r}: {what!r} is neither a station number nor a station "
                     f"identifier ({', '.join(known)})")


# --- tdm-export --------------------------------------------------------------------------
def add_tdm_export(subs):
    te = sub(subs, "tdm-export", "write a flight file's radar data as a CCSDS TDM",
             "pfep-graph tdm-export flight.h5 --out tracking.tdm")
    te.add_argument("flight", type=Path, help="flight file (HDF5)")
    te.add_argument("--out", type=Path, required=True, help="TDM file to write (required)")
    te.add_argument("--epoch0", default=None, help="UTC of liftoff (default: the flight file's)")
    te.add_argument("--spacecraft", default="PFEP-GRAPH-VEHICLE", help="participant name of the vehicle")


def cmd_tdm_export(args, progress):
    from ..analysis import tdm_interchange
    from ..data import flight

    out_file(args.out)
    fl = flight.read_file(args.flight)
    epoch0 = liftoff_utc(args.epoch0, fl, args.flight, required=True)
    tdm_interchange.flight_to_tdm(fl, args.out, epoch0, args.spacecraft)
    print(f"wrote {args.out}: {fl.n_obs} radar measurements")
    return EXIT_OK


# --- gnss-import / gnss-export -----------------------------------------------------------
def add_gnss_import(subs):
    gi = sub(subs, "gnss-import", "put the GNSS fixes of a CSV into a flight file",
             "pfep-graph gnss-import flight.h5 fixes.csv --out flight_gnss.h5\n"
             "  pfep-graph gnss-import flight.h5 more.csv --out flight_gnss.h5 --append")
    gi.add_argument("flight", type=Path, help="flight file with the telemetry (HDF5)")
    gi.add_argument("csv", type=Path, help="GNSS fixes CSV (ECEF position / velocity fixes with "
                                           "covariances; docs/schemas.md, 'GNSS fixes CSV')")
    gi.add_argument("--out", type=Path, required=True, help="flight file to write (required)")
    gi.add_argument("--epoch0", default=None,
                    help="UTC of liftoff, for a utc column (default: the flight file's)")
    gi.add_argument("--append", action="store_true",
                    help="add to the flight's fixes and keep its /truth; without it the fixes are "
                         "replaced and /truth is dropped (it described the replaced data)")
    gi.add_argument("--snap", type=float, default=1e-3,
                    help="largest distance (s) from a fix to a telemetry sample (default 0.001)")


def cmd_gnss_import(args, progress):
    from ..analysis import gnss_interchange
    from ..data import flight

    out_file(args.out)
    fl = flight.read_file(args.flight)
    epoch0 = liftoff_utc(args.epoch0, fl, args.flight)
    new = gnss_interchange.flight_with_gnss(fl, args.csv, epoch0, args.snap, args.append)
    flight.write(new, args.out)
    print(f"wrote {args.out}: {new.n_fixes} GNSS fixes from {len(new.receivers)} receiver(s) "
          f"({'added to' if args.append else 'replacing'} the flight's)")
    return EXIT_OK


def add_gnss_export(subs):
    ge = sub(subs, "gnss-export", "write a flight file's GNSS fixes as CSV",
             "pfep-graph gnss-export flight.h5 --out fixes.csv")
    ge.add_argument("flight", type=Path, help="flight file (HDF5)")
    ge.add_argument("--out", type=Path, required=True, help="CSV file to write (required)")


def cmd_gnss_export(args, progress):
    from ..analysis import gnss_interchange
    from ..data import flight

    out_file(args.out)
    n = gnss_interchange.flight_to_gnss_csv(flight.read_file(args.flight), args.out)
    print(f"wrote {args.out}: {n} GNSS fixes")
    return EXIT_OK
