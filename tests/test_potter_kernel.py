"""The compiled per-epoch loop of the filtered history (pfep_graph/estimation/graph/_potter.c).

It runs the same Potter update as the Python loop of filtered_potter._potter_segment, with
each epoch's rows formed from the observation rows and the condensed transition instead of
the condensed stack. Checked: it is built wherever a C compiler is (so that the figures of
BENCHMARKS.md are what an install gives), both loops give the same covariances on every
named case that takes the Potter path (1e-12 relative: the same calls, dsyrk instead of one
dgemm for S), both equal the sequential filter (1e-9, tests/test_graph.py holds the compiled
one on every case), and bad arguments are refused with an error, never a crash.
"""
from __future__ import annotations

import shutil
import sysconfig

import numpy as np
import pytest

from pfep_graph.data import nominal
from pfep_graph.estimation import graph, linearize, sequential
from pfep_graph.estimation.graph import filtered_potter
from pfep_graph.model.cases import get_case, named_cases


def _compiler() -> bool:
    cc = (sysconfig.get_config_var("CC") or "cc").split()[0]
    return shutil.which(cc) is not None


@pytest.fixture(scope="module")
def nom():
    return nominal.load()


def test_kernel_built_where_a_compiler_is():
    """setup.py builds the kernel as an optional extension: with a C compiler it must be
    there (a silent fall-back would measure the slower loop)."""
    if not _compiler():
        pytest.skip("no C compiler: the Python loop is used (the same covariances)")
    assert filtered_potter.compiled(), "the C compiler exists but _potter was not built"


def _potter_cases():
    out = []
    for name in sorted(named_cases()):
        c = get_case(name)
        if not c.guidance_neglected and not c.tracking_neglected and not c.telemetry_psd_m2_s3:
            out.append(name)
    return out


@pytest.mark.skipif(not filtered_potter.compiled(), reason="the compiled loop is not built")
@pytest.mark.parametrize("name", _potter_cases())
def test_compiled_equals_python_loop(nom, name, monkeypatch):
    """Compiled and Python loops: every sigma at every epoch to 1e-12 relative, the final
    joint to 1e-12 of its scale; and the compiled one equals the filter at 1e-9."""
    ls = linearize.build(get_case(name), nom)
    mid = ls.n_epochs // 2
    fast = graph.filtered_covariance(ls, output_epochs=[mid])
    monkeypatch.setattr(filtered_potter, "_potter", None)
    slow = graph.filtered_covariance(ls, output_epochs=[mid])
    ok = slow.sigma > 0
    assert np.array_equal(fast.sigma > 0, ok)
    assert np.max(np.abs(fast.sigma[ok] - slow.sigma[ok]) / slow.sigma[ok]) < 1e-12
    for k in (mid, ls.n_epochs - 1):
        a, b = fast.p_full[k], slow.p_full[k]
        s = np.sqrt(np.outer(np.diag(b), np.diag(b)))
        nz = s > 0
        assert np.max(np.abs(a - b)[nz] / s[nz]) < 1e-12
    res = sequential.run(ls)
    assert np.max(np.abs(fast.sigma[ok] - res.sigma[ok]) / res.sigma[ok]) < 1e-9


def _call(k, ut, h, g, tr, bpos, nl, k0, bounds, n, n_ep, w=None, px=None, va=None, vp=None,
          slots=None):
    """potter_epochs with slot j of every row on B-space column j (g: the slot values)."""
    slots = np.tile(np.arange(g.shape[1], dtype=np.int64), (g.shape[0], 1)) if slots is None else slots
    w = np.zeros((0, n - nl)) if w is None else w
    px = np.zeros((n_ep, 6, 6)) if px is None else px
    va = np.zeros((n_ep, n)) if va is None else va
    vp = np.zeros((n_ep, w.shape[0])) if vp is None else vp
    return k.potter_epochs(ut, h, slots, g, tr, 6, bpos, nl, k0, bounds, w, px, va, vp, n, n_ep)


@pytest.mark.skipif(not filtered_potter.compiled(), reason="the compiled loop is not built")
def test_kernel_refuses_bad_arguments():
    """Wrong dtype, order or sizes: ValueError naming the argument."""
    k = filtered_potter._potter
    n, m, k_ep = 3, 2, 2
    ut = np.asfortranarray(np.eye(n))
    h = np.ones((m, 6))
    g = np.ones((m, 2))
    tr = np.zeros((k_ep, 6, 9))
    bpos = np.array([0, 1], dtype=np.int64)
    bounds = np.array([0, m], dtype=np.int64)
    assert _call(k, ut, h, g, tr, bpos, 2, 0, bounds, n, 1) == -1      # a good call
    with pytest.raises(ValueError, match="ut"):
        _call(k, np.eye(n, dtype=np.float32), h, g, tr, bpos, 2, 0, bounds, n, 1)
    with pytest.raises(ValueError, match="bpos"):
        _call(k, ut, h, g, tr, bpos.astype(np.int32), 2, 0, bounds, n, 1)
    with pytest.raises(ValueError, match="bounds"):
        _call(k, ut, h, g, tr, bpos, 2, 0, np.array([0, m + 5]), n, 1)
    with pytest.raises(ValueError, match="shapes"):
        _call(k, ut, h, g, tr, bpos, 2, 1, np.array([0, m, m]), n, 2)
    with pytest.raises(ValueError, match="va"):
        _call(k, ut, h, g, tr, bpos, 2, 0, bounds, n, 1, va=np.zeros((1, n + 1)))
    with pytest.raises(ValueError, match="vals"):
        _call(k, ut, h, np.ones((m, 4))[:, ::2], tr, bpos, 2, 0, bounds, n, 1)
    with pytest.raises(ValueError, match="slots"):      # a slot beyond B-space
        _call(k, ut, h, g, tr, bpos, 2, 0, bounds, n, 1, slots=np.array([[0, 7], [0, 1]]))


@pytest.mark.skipif(not filtered_potter.compiled(), reason="the compiled loop is not built")
def test_kernel_reports_an_indefinite_innovation():
    """A NaN row makes the innovation covariance fail its Cholesky: the index of the epoch
    comes back (the caller raises IllPosedError naming it)."""
    k = filtered_potter._potter
    n = 2
    ut = np.asfortranarray(np.eye(n))
    h = np.zeros((2, 6))
    g = np.array([[1.0, 0.0], [np.nan, 0.0]])
    tr = np.zeros((3, 6, 8))
    bpos = np.array([0, 1], dtype=np.int64)
    assert _call(k, ut, h, g, tr, bpos, 2, 0, np.array([0, 1, 2]), n, 2) == 1
