"""The thread policy (pfep_graph.estimation.threads): small-matrix paths in one BLAS
thread, scoped to the call; local Dask workers never oversubscribe the cores."""
from __future__ import annotations

import pytest
from threadpoolctl import threadpool_info

from pfep_graph.analysis import dask_cluster as cluster
from pfep_graph.data import nominal
from pfep_graph.errors import InputError
from pfep_graph.estimation import graph, linearize, sequential, threads
from pfep_graph.estimation.graph import chain
from pfep_graph.model.cases import Case


def _blas_threads():
    return {d["filepath"]: d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"}


@pytest.fixture(scope="module")
def tiny():
    case = Case("tiny_threads", guidance=(1, 2, 17), tracking=(101, 104), stations=(1,))
    return linearize.build(case, nominal.load(), epochs=list(range(0, 5660, 200)) + [5660])


def test_scope_sets_and_restores():
    """Inside the scope every BLAS library runs one thread; after it, what was there before."""
    before = _blas_threads()
    with threads.small_matrix_threads():
        assert set(_blas_threads().values()) == {1}
    assert _blas_threads() == before
    assert threads.worker_blas_threads(1) == threads.available_cores()
    assert threads.worker_blas_threads(threads.available_cores() + 5) == 1


def test_estimators_run_single_threaded(tiny, monkeypatch):
    """The graph's elimination and filtered pass and the sequential filter's
    updates see one BLAS thread, with no environment variable set."""
    seen = []

    def spy(fn):
        def wrapped(*a, **k):
            seen.append((fn.__name__, set(_blas_threads().values())))
            return fn(*a, **k)
        return wrapped

    monkeypatch.setattr(chain, "condensed_transition", spy(chain.condensed_transition))
    monkeypatch.setattr(sequential, "_joseph_vector", spy(sequential._joseph_vector))
    sol = graph.solve_covariance(tiny)
    sol.filtered_history()
    sequential.run(tiny)
    names = {n for n, _ in seen}
    assert names == {"condensed_transition", "_joseph_vector"}
    assert all(t == {1} for _, t in seen)


def test_reconstruction_runs_single_threaded(monkeypatch):
    """A reconstruction, its separability diagnostics included (eigh of the
    bias information: measured 0.37 s a call beside busy processes with the
    default threads, milliseconds in one), sees one BLAS thread."""
    from pfep_graph.analysis import simulate
    from pfep_graph.estimation import reconstruct, separability
    seen = []
    eigh = separability.np.linalg.eigh

    def spy(a):
        seen.append(set(_blas_threads().values()))
        return eigh(a)
    monkeypatch.setattr(separability.np.linalg, "eigh", spy)
    fl = simulate.simulate(seed=2, rate_hz=0.2)
    reconstruct.reconstruct(fl)
    assert seen and all(t == {1} for t in seen)


def test_local_cluster_respects_the_cores(monkeypatch):
    """A local cluster's workers x BLAS threads never exceed the cores: each
    worker reports its BLAS threads (and runs with glibc's adaptive malloc);
    more workers than cores is refused."""
    import os
    with cluster.dask_client(n_workers=1) as client:
        info = client.run(lambda: ([d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"],
                                   os.environ.get("MALLOC_TRIM_THRESHOLD_")))
    ((per_worker, trim),) = info.values()
    assert max(per_worker) * 1 <= threads.available_cores()
    assert trim is None                      # glibc's adaptive malloc, not Dask's fixed threshold
    assert cluster.local_worker_env(2)["OPENBLAS_NUM_THREADS"] == str(max(1, threads.available_cores() // 2))
    with pytest.raises(InputError, match="--workers"):
        with cluster.dask_client(n_workers=threads.available_cores() + 1):
            pass
