"""The GNSS fix factor (one ECEF position or velocity fix, a 3-vector)."""
from __future__ import annotations

import gtsam
import numpy as np

from pfep_graph.physics.observables import observe_fix


def gnss_factor(kind: str, key_x, t_s: float, measured, covariance, frame, bias=None, clock=None,
                accel_li_m_s2=None):
    """A GNSS fix of ``kind`` at time t from a receiver on the vehicle.

    Parameters
    ----------
    kind : str
        ``"gnss_position"`` (ECEF position, m) or ``"gnss_velocity"`` (ECEF velocity
        relative to the Earth, m/s).
    key_x : int
        Key of the 6-D state at t.
    measured : array_like, shape (3,)
        The fix (ECEF, SI).
    covariance : array_like, shape (3, 3)
        Its random-error covariance (ECEF).
    frame : pfep_graph.physics.frames.LaunchFrame
    bias : (key, (i_x, i_y, i_z), (sigma_x, sigma_y, sigma_z)) or None
        The receiver-bias components of this kind in one block (an index None: that axis
        not modelled).
    clock : (key, index, sigma) or None
        The receiver's time-tag error.

    Residual: model(x, bias) - measured (3,), weighted by ``covariance``.
    """
    keys = [key_x]
    bias_spec = None
    if bias is not None:
        key, idx, sig = bias
        if len(idx) != 3 or len(sig) != 3:
            raise ValueError(f"bias = {bias!r}: give (key, three indices, three sigmas)")
        bias_spec = (key, tuple(idx), tuple(sig))
        keys.append(key)
    if clock is not None and clock[0] not in keys:
        keys.append(clock[0])
    y_meas = np.asarray(measured, dtype=float).reshape(3)
    model = gtsam.noiseModel.Gaussian.Covariance(np.asarray(covariance, dtype=float))
    t = np.array([t_s])
    acc = None if accel_li_m_s2 is None else np.atleast_2d(accel_li_m_s2)

    def error(this, values, jacobians):
        x = values.atVector(key_x)
        b = np.zeros(3)
        if bias_spec is not None:
            vb = values.atVector(bias_spec[0])
            for j, (i, s) in enumerate(zip(bias_spec[1], bias_spec[2])):
                if i is not None:
                    b[j] = vb[i] * s
        ck = None if clock is None else values.atVector(clock[0])[clock[1]] * clock[2]
        ob = observe_fix(kind, t, x[None, :], frame, bias=b, clock_s=ck, accel_li_m_s2=acc)
        if jacobians is not None:
            blocks = {k: np.zeros((3, values.atVector(k).size)) for k in keys[1:]}
            jacobians[0] = ob.h[0]
            if bias_spec is not None:
                for j, (i, s) in enumerate(zip(bias_spec[1], bias_spec[2])):
                    if i is not None:
                        blocks[bias_spec[0]][:, i] += ob.g_bias[0][:, j] * s
            if clock is not None:
                blocks[clock[0]][:, clock[1]] += ob.g_clock[0] * clock[2]
            for n, k in enumerate(keys[1:]):
                jacobians[1 + n] = blocks[k]
        return ob.y[0] - y_meas

    return gtsam.CustomFactor(model, keys, error)
