"""Dask clients for pfep-graph's independent jobs (studies, Monte Carlo runs).

A local cluster by default, or an existing scheduler at ``scheduler``
(``tcp://host:8786``) when a user outgrows one machine. The local cluster's
scheduler and workers listen on the loopback address only; its dashboard is off
unless asked for (``dashboard=True``; it needs bokeh). The scheduler's HTTP server
(Dask's health and metrics routes, and the dashboard's pages) takes a free port on
127.0.0.1. Nothing listens beyond loopback unless the user gives an address.

Threads (the policy of :mod:`pfep_graph.estimation.threads`): a local cluster runs
``n_workers`` single-threaded worker processes (GTSAM and the small BLAS
calls release no GIL worth sharing, so processes, not threads), at most one
per core, each with ``cores // n_workers`` BLAS threads, set in the worker's
environment before it starts: workers x threads x BLAS threads never exceed
the cores. Inside a worker the small-matrix paths still run in one BLAS
thread (scoped by :mod:`pfep_graph.estimation.threads`). Dask's own periodic
housekeeping is slowed down for a local cluster (:data:`QUIET_HOUSEKEEPING`).
"""
from __future__ import annotations

import contextlib

from ..estimation.threads import available_cores, worker_blas_threads

BLAS_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
LOOPBACK = "127.0.0.1"      # the local cluster listens here only
# Dask's housekeeping, slowed down for a local cluster of a few long tasks: its statistical
# profiler samples every task thread's stack every 10 ms (for the dashboard's profile page;
# kept when the dashboard is asked for), the event loops check their own latency every
# 20 ms, the nannies poll their workers' memory every 100 ms and the system monitors run
# every 500 ms, all on the same cores as the tasks. Measured on 40 Monte Carlo flights on
# 2 cores: the parent process (scheduler, client, nannies) 0.45-0.71 s CPU instead of
# 0.83-1.40 s; memory limits are still checked every second.
QUIET_HOUSEKEEPING = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
}


def _connect(client_cls, scheduler: str):
    """A client of the scheduler at ``scheduler``, or InputError saying why not."""
    from ..errors import InputError
    try:
        return client_cls(scheduler)
    except ValueError as exc:        # dask: missing port, unknown scheme
        raise InputError(f"--scheduler {scheduler!r} is not a Dask scheduler address ({exc}); give "
                         "e.g. tcp://host:8786") from None
    except (OSError, TimeoutError) as exc:
        raise InputError(f"--scheduler {scheduler}: no Dask scheduler answers there ({exc}); check "
                         "the address, or leave out --scheduler for a local cluster") from None


def local_worker_env(n_workers: int) -> dict:
    """Environment of each local worker process, set before it starts: its
    BLAS thread count, and glibc's own malloc tuning. Dask's default sets
    MALLOC_TRIM_THRESHOLD_=65536, which also turns off glibc's adaptive
    mmap threshold, so that every numpy temporary above 128 kB is mapped and
    unmapped again: measured 0.43 s instead of 0.31 s a Monte Carlo flight.
    (None unsets the variable.)"""
    n = str(worker_blas_threads(n_workers))
    env = {k: n for k in BLAS_ENV}
    env["MALLOC_TRIM_THRESHOLD_"] = None
    return env


@contextlib.contextmanager
def _workers_ignore_sigint():
    """Start the local worker processes with SIGINT ignored (a disposition a new
    process inherits, and Python keeps): Ctrl-C reaches the whole process group,
    and only the command itself is to answer it (one line, exit 130), then close
    the cluster; without this every worker and nanny prints its own traceback.
    The command's own handler is restored as soon as the workers are up."""
    import signal
    import threading
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, n_workers: int = 2, dashboard: bool = False):
    """Yield a ``dask.distributed.Client``; close it (and a local cluster) after.

    A ``scheduler`` that is not an address or does not answer is an
    :class:`~pfep_graph.errors.InputError` naming ``--scheduler``."""
    from dask.distributed import Client, LocalCluster

    from ..errors import InputError
    if n_workers < 1:
        raise InputError(f"n_workers = {n_workers}: give at least one worker process")
    cluster = None
    if scheduler:
        client = _connect(Client, scheduler)
    else:
        cores = available_cores()
        if n_workers > cores:
            raise InputError(f"--workers {n_workers}: this machine has {cores} core(s) for a local "
                             f"cluster; give at most {cores} (more workers only wait for each "
                             "other), or --scheduler for a larger cluster")
        import dask
        pre = dict(dask.config.get("distributed.nanny.pre-spawn-environ"))
        pre.update(local_worker_env(n_workers))
        quiet = dict(QUIET_HOUSEKEEPING)
        if dashboard:                 # the dashboard's profile page needs the profiler
            quiet.pop("distributed.worker.profile.enabled")
        with dask.config.set({"distributed.nanny.pre-spawn-environ": pre, **quiet}):
            # the scheduler's HTTP server (health, metrics; the dashboard's pages when asked
            # for) always runs in distributed: on loopback, a free port (":0" was every
            # interface; None is port 8787, with a warning when that is taken)
            with _workers_ignore_sigint():
                cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                                       host=LOOPBACK, silence_logs=50,   # CRITICAL: no raw worker log line reaches the console
                                       dashboard_address=f"{LOOPBACK}:0",
                                       scheduler_kwargs={"dashboard": bool(dashboard)})
        client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
