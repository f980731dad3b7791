"""Dask clients for afmfit: connect to a scheduler or start a local cluster, check the workers.

`--dask ADDRESS` connects to a running scheduler, `--dask local[:N]` starts a LocalCluster of N
worker processes with afmfit's settings (below); every worker runs one BLAS thread
(:mod:`afmfit.parallel`). The paths a batch reads must be reachable from the workers (checked
on the first chunk). Used by ``afmfit fit`` (:mod:`afmfit.distributed`) and ``afmfit
build-table`` (:mod:`afmfit.forcetable.build`). dask.distributed is an optional dependency
(``pip install 'afmfit[dask]'``), imported here only when a client is asked for.
"""

from __future__ import annotations

import logging
import os
from contextlib import ExitStack, contextmanager
from typing import Any

from .errors import InputError

INSTALL_HINT = "--dask needs dask.distributed: pip install 'afmfit[dask]'"
#: Dask settings of the clusters afmfit starts (--dask local): a task whose worker dies is run
#: once more elsewhere, then reported (a file that kills its worker twice becomes its error
#: row; Dask's default, 3, wastes workers). The rest quiets the periodic callbacks that the
#: scheduler and the nannies run in this process and the workers in theirs (their defaults:
#: event-loop tick 20 ms, statistical profiler 10 ms, memory monitor 100 ms, system monitor
#: 500 ms, and a GIL sampler every 1 ms where gilknocker is installed): on a laptop they share
#: the cores with the fit. Dask sets MALLOC_TRIM_THRESHOLD_ in its workers (to give freed
#: memory back to the OS); that fixes glibc's mmap threshold too, so every array over 128 kB
#: is mapped and unmapped afresh: the fit runs ~15 % slower. The cluster closes a nanny whose
#: worker has been gone for lost-worker-timeout (15 s) after any of its deaths, even while the
#: nanny restarts it: a file that kills workers in quick succession, on a loaded machine, left
#: the cluster with fewer workers, or none, and the batch waiting for ever; the nannies restart
#: their workers themselves. Clusters started by the user get none of this: docs/dask.md says
#: what to put in their Dask configuration
LOCAL_CONFIG = {
    "distributed.scheduler.allowed-failures": 1,
    "distributed.deploy.lost-worker-timeout": "1 day",
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    "distributed.admin.tick.interval": "500ms",
    "distributed.worker.profile.enabled": False,
    "distributed.worker.memory.monitor-interval": "500ms",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.admin.system-monitor.gil.enabled": False,
}


def _import_distributed():
    try:
        import distributed
    except ImportError:
        raise InputError(INSTALL_HINT) from None
    return distributed


def parse_dask(text: str) -> tuple[str, Any]:
    """``"local"`` -> ("local", None), ``"local:3"`` -> ("local", 3), else ("address", text)."""
    text = (text or "").strip()
    if text == "local":
        return "local", None
    if text.startswith("local:"):
        n = text.split(":", 1)[1]
        if not n.isdigit() or int(n) < 1:
            raise InputError(f"--dask {text}: give local:N with N >= 1 worker processes")
        return "local", int(n)
    if not text:
        raise InputError("--dask needs a scheduler address (tcp://host:8786) or local[:N]")
    return "address", text


def _pin_blas(worker=None) -> None:
    from .parallel import pin_blas_threads

    pin_blas_threads()


@contextmanager
def dask_client(spec: str):
    """A connected ``distributed.Client`` for ``--dask`` `spec`; a LocalCluster is closed after.

    Raises
    ------
    InputError
        dask is not installed, or the scheduler cannot be reached.
    """
    distributed = _import_distributed()
    kind, value = parse_dask(spec)
    with ExitStack() as settings:
        yield from _client(distributed, spec, kind, value, settings)


def _client(distributed, spec, kind, value, settings: ExitStack):
    """The body of :func:`dask_client`; LOCAL_CONFIG stays set in `settings` (closed after
    the cluster)."""
    cluster = None
    try:
        if kind == "local":
            import dask

            from .parallel import single_blas_thread_env

            n = value or os.cpu_count() or 1
            # for the cluster's whole life: it reads some settings when things happen (a
            # worker lost), not only when it starts
            settings.enter_context(dask.config.set(LOCAL_CONFIG))
            with single_blas_thread_env():
                # silence_logs: a worker's warnings (cancelled tasks on Ctrl-C, a restart)
                # are not the user's concern; what matters becomes a row or one line
                cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1,
                                                   processes=True, dashboard_address=":0",
                                                   silence_logs=logging.ERROR)
            client = distributed.Client(cluster)
        else:
            try:
                client = distributed.Client(value, timeout="10s")
            except (OSError, TimeoutError) as exc:
                raise InputError(f"--dask {value}: cannot reach the scheduler ({exc}); start "
                                 "one (dask scheduler) or use --dask local") from None
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - cluster start-up raises many kinds
        if cluster is not None:
            cluster.close()
        raise InputError(f"--dask {spec}: cannot start the cluster ({exc})") from None
    try:
        prepare_client(client)
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def prepare_client(client) -> None:
    """Pin one BLAS thread in `client`'s workers, also in workers that start later."""
    from distributed.diagnostics.plugin import WorkerPlugin

    class PinBlas(WorkerPlugin):
        name = "afmfit-pin-blas"

        def setup(self, worker):
            _pin_blas(worker)

    client.register_plugin(PinBlas(), name=PinBlas.name)


def n_workers(client) -> int:
    """The number of workers the scheduler knows (at least 1)."""
    try:
        return max(1, len(client.scheduler_info().get("workers", {})))
    except Exception:  # noqa: BLE001
        return 1


def _missing_paths(paths: list[str], folder: bool = False) -> list[str]:
    """On a worker: the paths it cannot open (files; folders with `folder`)."""
    ok = os.path.isdir if folder else os.path.isfile
    return [p for p in paths if not ok(p)]


def check_reachable(client, paths: list[str], *, folder: bool = False) -> None:
    """InputError unless a worker can open `paths` (files, or folders with `folder`), or if
    it cannot run afmfit's code at all (not installed there, a missing dependency)."""
    try:
        missing = client.submit(_missing_paths, paths, folder, pure=False).result()
    except Exception as exc:  # noqa: BLE001 - whatever the worker raised, it is its set-up
        why = " ".join(f"{type(exc).__name__}: {exc}".split())[:200]
        raise InputError(f"the Dask workers cannot run afmfit ({why}): install the same afmfit "
                         "and its dependencies where they run") from None
    if missing:
        raise InputError(f"the Dask workers cannot open {missing[0]}"
                         + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else "")
                         + ": the paths must be reachable from the workers (a shared file "
                           "system; give absolute paths to a remote cluster)")
