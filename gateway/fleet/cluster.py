"""The Dask cluster a run uses: a LocalCluster on this machine, or an existing one.

Local: ``workers`` processes of one thread each (the analysis is pure Python: threads
would share one interpreter lock), scheduler and workers bound to 127.0.0.1, no
dashboard. Existing: ``Client(address)`` with a short connect timeout, so a wrong
address fails in seconds, not after Dask's default 30 s. Either way the workers must
import this package: checked before anything is submitted.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
import time
from collections.abc import Iterator
from types import ModuleType
from typing import TYPE_CHECKING

from gateway.errors import ConfigError, GatewayError

if TYPE_CHECKING:
    from distributed import Client

CONNECT_TIMEOUT_S = 5.0
# Dask's own background work, measured here on an idle LocalCluster of one worker: 31 ms/s
# of CPU in the worker and 34 ms/s in this process by default, mostly the statistical
# profiler (every 10 ms, for a dashboard we do not run) and the event-loop check (every
# 20 ms); with these, 10 and 15 ms/s. A busy worker pays it too, against the analysis.
QUIET_WORKERS = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
}
WORKERS_TIMEOUT_S = 10.0  # a scheduler without workers would leave every task waiting
_INSTALL = "pip install 'crane-gateway[fleet]'"


class FleetError(GatewayError):
    """The cluster cannot be used (no scheduler answers, no workers, workers without us)."""


def default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _distributed() -> ModuleType:
    """dask.distributed, imported only when a run needs it (the crane's box has none)."""
    try:
        import distributed
    except ImportError as exc:
        raise FleetError(f"fleet needs dask.distributed and pyarrow: {_INSTALL}") from exc
    return distributed


@contextlib.contextmanager
def open_client(
    scheduler: str | None = None, workers: int | None = None, quiet: bool = True
) -> Iterator[Client]:
    """A client of the cluster, closed (with a cluster we started) on leaving."""
    distributed = _distributed()
    import dask

    # quiet: what goes wrong reaches the person as this run's notes and errors, not as
    # Dask's log lines and tracebacks (a lost scheduler logs one per pending reconnect)
    level = logging.CRITICAL if quiet else logging.WARNING
    with contextlib.ExitStack() as stack:
        stack.enter_context(distributed.utils.silence_logging_cmgr(level))
        if scheduler is None:
            n = workers if workers is not None else default_workers()
            if n < 1:
                raise ConfigError("--workers", "", f"must be >= 1, got {n}")
            try:
                with _workers_ignore_ctrl_c(), dask.config.set(QUIET_WORKERS):
                    cluster = distributed.LocalCluster(
                        n_workers=n,
                        threads_per_worker=1,
                        processes=True,
                        host="127.0.0.1",
                        scheduler_port=0,
                        dashboard_address=None,
                        # its HTTP server (health, metrics) runs anyway: on a free loopback
                        # port, not on 8787, which another cluster here may hold
                        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                        silence_logs=level,
                    )
            except Exception as exc:
                raise FleetError(f"cannot start a local Dask cluster: {exc}") from exc
            stack.enter_context(cluster)
            client = stack.enter_context(distributed.Client(cluster, set_as_default=False))
        else:
            if workers is not None:
                raise ConfigError("--workers", "", "is for the local cluster; not with --scheduler")
            _check_address(scheduler)
            try:
                client = distributed.Client(
                    scheduler, timeout=CONNECT_TIMEOUT_S, set_as_default=False
                )
            except (OSError, ValueError, TypeError) as exc:
                why = str(exc) or type(exc).__name__
                if isinstance(exc, OSError) and "Timed out" in why:
                    why = f"no Dask scheduler answered within {CONNECT_TIMEOUT_S:.0f} s"
                raise FleetError(f"--scheduler: {scheduler}: {why}") from None
            stack.enter_context(client)
            _wait_for_workers(client, scheduler)
        _check_workers(client)
        yield client


@contextlib.contextmanager
def _workers_ignore_ctrl_c() -> Iterator[None]:
    """Worker processes started meanwhile inherit SIGINT ignored: Ctrl-C reaches the whole
    process group, and it is this process's to handle (keep the rows, stop the cluster),
    not a traceback from every worker."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _check_address(address: str) -> None:
    """A malformed address fails here: a Client half made of one hangs in its __del__."""
    from distributed.comm.addressing import get_address_host_port

    try:
        _, port = get_address_host_port(address)
    except ValueError as exc:
        raise FleetError(f"--scheduler: {address}: {exc}") from None
    if not 0 < port < 65536:
        raise FleetError(f"--scheduler: {address}: port {port} out of range")


def _wait_for_workers(client: Client, address: str) -> None:
    deadline = time.monotonic() + WORKERS_TIMEOUT_S
    while not client.scheduler_info().get("workers"):
        if time.monotonic() > deadline:
            raise FleetError(
                f"--scheduler: {address}: the scheduler has no workers "
                f"(waited {WORKERS_TIMEOUT_S:.0f} s)"
            )
        time.sleep(0.2)


def _check_workers(client: Client) -> None:
    import gateway
    from gateway.fleet.task import worker_version

    try:
        versions = client.run(worker_version)
    except Exception as exc:
        raise FleetError(
            f"the Dask workers cannot run crane-gateway ({type(exc).__name__}: {exc}); "
            f"install it on every worker: {_INSTALL}"
        ) from exc
    other = {v for v in versions.values() if v != gateway.__version__}
    if other:
        raise FleetError(
            f"the Dask workers run crane-gateway {', '.join(sorted(other))}, this client "
            f"{gateway.__version__}: their rows would differ; install the same version"
        )
