"""The parameters of a case: guidance error sources and tracking biases with their priors.

A :class:`Param` is one bias of the state: a guidance error source (by program number) or a
tracking bias (by Appendix A code), with its prior standard deviation under the case's sigma
convention (docs/design.md, "Sigma convention") and sigma factors. Also the case's other prior
settings: each source's coefficient scale, the initial-state covariance and the process-noise
density of the dynamics.
"""
from __future__ import annotations


import numpy as np

from ..data.report_tables import (
    ERROR_TYPE_UNITS_SI,
    ERROR_TYPES,
    load_error_sources,
    split_code,
)
from ..errors import CaseError
from .mission import get_mission
from .param import Param  # noqa: F401  (the parameter type lives in model/param.py)

SIGMA_CONVENTION_FACTOR = {"report": 1.0, "physical": 1.0 / 3.0}
# what sqrt(P) means under each convention (docs/design.md, "Sigma convention"): written beside
# every uncertainty the package prints or writes
SIGMA_CONVENTION_NOTE = {
    "report": "report convention: every sigma is sqrt(P), with the report's tabulated '3 sigma' prior "
              "values used as 1-sigma (as the 1967 program did), so sqrt(P) is the report's '3 sigma'",
    "physical": "physical convention: every sigma is sqrt(P), a physical 1-sigma (the report's tabulated "
                "'3 sigma' prior values divided by 3)",
}


def sigma_tag(sigma_convention: str) -> str:
    """A short label of what a printed sigma is, e.g. for console lines."""
    return ("sqrt P, report convention = the report's '3 sigma'" if sigma_convention == "report"
            else "sqrt P, physical 1-sigma")


def guidance_prior_sigmas(case):
    srcs = {s.program: s for s in load_error_sources()}
    conv = SIGMA_CONVENTION_FACTOR[case.sigma_convention]
    out = []
    own = dict(case.guidance_sigma)
    for p in case.guidance:
        s = srcs[p]
        sig = own.get(p, s.sigma) * conv * case.guidance_sigma_factor
        out.append(Param(p, "guidance", s.name, sig, s.unit_si, p in case.guidance_neglected))
    return out


def coefficient_scale(case, g_scale: float) -> np.ndarray:
    """Effective multiplier of each guidance source's sensitivity, (d,).

    The g-sensitive sources 22-30 carry the inferred scale in the
    reproduction configuration (their priors stay the report's literal
    values, as Appendix A prints them); every other source 1.
    """
    srcs = {s.program: s for s in load_error_sources()}
    return np.array([g_scale if srcs[p].g_sensitive else 1.0 for p in case.guidance])


def tracking_params(case, stations=None):
    """Tracking parameters of the case's codes, with the sigmas of the case's mission's
    stations (or of ``stations``, station objects with ``number``, ``label`` and
    ``bias_sigma(error_type)``), a code's own ``tracking_sigma`` replacing its station's."""
    conv = SIGMA_CONVENTION_FACTOR[case.sigma_convention]
    out = []
    by_number = {int(s.number): s for s in (stations or get_mission(case.mission).stations)}
    own = dict(case.tracking_sigma)
    for code in case.tracking:
        st, et = split_code(code)
        s = by_number[st] if st in by_number else get_mission(case.mission).station(st)
        try:
            base = own.get(code, s.bias_sigma(et))
        except KeyError as exc:
            raise CaseError(f"case {case.name!r}: tracking code {code}: {exc.args[0]}") from None
        sig = base * conv * case.tracking_sigma_factor
        if sig <= 0.0:
            raise ValueError(f"tracking code {code}: Table 5-2 sigma is zero; leave it out of the case")
        out.append(Param(code, "tracking", f"{s.label} {ERROR_TYPES[et]}", sig,
                         ERROR_TYPE_UNITS_SI[et], code in case.tracking_neglected, st, et,
                         getattr(s, "id", None)))
    return out


def initial_state_covariance(case) -> np.ndarray:
    """P0 of the 6-D state at liftoff (li: position m, velocity m/s), (6, 6)."""
    return np.diag([case.initial_position_sigma_m**2] * 3 + [case.initial_velocity_sigma_m_s**2] * 3)


def process_noise_psd(case) -> float:
    """PSD of the white acceleration noise on the dynamics (m^2/s^3): the
    telemetry noise, or with no telemetry the unknown thrust."""
    return case.telemetry_psd_m2_s3 if case.telemetry else case.thrust_psd_m2_s3
