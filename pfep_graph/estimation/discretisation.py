"""The error of treating the telemetry as piecewise-constant acceleration, as a covariance
floor derived from the telemetry (issue 10 item 5; docs/design.md, "Piecewise-constant
telemetry floor").

The dynamics integrate each telemetry interval [t_k, t_k + h_k] with the interval's mean sensed
acceleration abar_k = dv_k / h_k. The velocity increments are then exact, but the position is
not: with a true acceleration a(t_k + tau) = abar_k + j_k (tau - h_k / 2) (jerk j_k over the
interval), the position increment integral_0^h (h - tau) a(tau) dtau differs from the mean's
h^2 abar / 2 by -j_k h_k^3 / 12. The errors add without growing (no velocity error, the gravity
gradient acts over seconds on centimetres), so the position of an epoch at sample n is off by

    d(t_n) = sum_{k < n} (h_k^2 / 12) (a(t_{k+1}) - a(t_k))     (uniform h: (h^2/12)(a(t) - a(0)))

with a at the samples from the means of adjacent intervals (the ends extrapolated linearly),
in the platform axes of the telemetry (li). Nothing is tuned. The reconstruction adds
diag(d(t)^2) per axis to each epoch's position covariance: the estimate's error that the
estimator's own model cannot see, a few centimetres at most (largest at first-stage cut-off),
decisive only in the first seconds, where the known state at liftoff leaves the smoothed
covariance near zero.
"""
from __future__ import annotations

import numpy as np


def sample_acceleration_m_s2(t_s, dv_m_s) -> np.ndarray:
    """Sensed acceleration at the telemetry samples (N+1, 3) from the
    increments (N, 3): the mean of the two adjacent intervals' mean
    accelerations, each end extrapolated linearly from its two intervals."""
    t = np.asarray(t_s, dtype=float)
    h = np.diff(t)
    abar = np.asarray(dv_m_s, dtype=float) / h[:, None]
    if abar.shape[0] < 2:
        return np.vstack([abar, abar])
    mid = (abar[1:] * h[:-1, None] + abar[:-1] * h[1:, None]) / (h[:-1] + h[1:])[:, None]
    first = abar[0] + (abar[0] - abar[1]) * h[0] / (h[0] + h[1])
    last = abar[-1] + (abar[-1] - abar[-2]) * h[-1] / (h[-1] + h[-2])
    return np.vstack([first, mid, last])


def piecewise_constant_offset_m(t_s, dv_m_s) -> np.ndarray:
    """Position offset d(t_n) (N+1, 3) of the piecewise-constant integration
    at every telemetry sample (see the module docstring)."""
    t = np.asarray(t_s, dtype=float)
    h = np.diff(t)
    a = sample_acceleration_m_s2(t, dv_m_s)
    step = (h * h / 12.0)[:, None] * np.diff(a, axis=0)
    return np.vstack([np.zeros(3), np.cumsum(step, axis=0)])


def piecewise_constant_floor(t_s, dv_m_s, samples) -> np.ndarray:
    """State covariance floor (K, 6, 6) at the telemetry ``samples`` (indices):
    diag(d^2) on the position block, zero elsewhere."""
    d = piecewise_constant_offset_m(t_s, dv_m_s)[np.asarray(samples, dtype=int)]
    out = np.zeros((d.shape[0], 6, 6))
    idx = np.arange(3)
    out[:, idx, idx] = d * d
    return out
