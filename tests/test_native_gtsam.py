"""scripts/native_gtsam.py: the public factors in GTSAM's own Levenberg-Marquardt
optimiser give pfep-graph's reconstruction (issue 12, item 7)."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from pfep_graph.analysis import simulate
from pfep_graph.estimation import reconstruct

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "native_gtsam.py"


@pytest.fixture(scope="module")
def native():
    spec = importlib.util.spec_from_file_location("native_gtsam", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_native_lm_equals_reconstruct(native):
    """A 60 s simulated flight with telemetry noise (no constraint rows):
    GTSAM's LevenbergMarquardtOptimizer on the graph of public factors
    converges to pfep-graph's reconstruction: trajectory to 1e-6 of the
    correction the estimators made (and of a sigma), every state and bias
    sigma and every bias estimate to 1e-6 relative; the sigmas recovered from
    GTSAM's sequential QR equal a dense QR of the same linearised graph to
    1e-9 (measured 1.8e-11 on the full 1 Hz flight, BENCHMARKS.md)."""
    fl = native.truncate(simulate.simulate(seed=3, rate_hz=1.0), 60.0)
    case = native.native_case()
    ng = native.NativeGraph(fl, case)
    lm = native.solve_lm(ng, max_iterations=20, rel_tol=1e-10)
    assert lm["converged"]
    rec = reconstruct.reconstruct(fl, case=case, edit_sigma=None, tol=1e-7, max_iter=30)
    cmp_ = native.compare(ng, lm, rec, np.arange(ng.ep.size), dense=True)
    assert cmp_["trajectory_rel_to_correction"] < 1e-6
    assert cmp_["trajectory_over_sigma"] < 1e-6
    assert cmp_["state_sigma_rel"] < 1e-6
    assert cmp_["bias_sigma_rel"] < 1e-6
    assert cmp_["bias_estimate_over_sigma"] < 1e-6
    assert cmp_["state_sigma_rel_dense"] < 1e-9
    assert cmp_["bias_sigma_rel_dense"] < 1e-9
