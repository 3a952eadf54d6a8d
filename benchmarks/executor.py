"""Where benchmark jobs run: a local pool (the default) or an existing distributed engine's executor.

``executor("", jobs)`` is a local process pool of ``jobs`` workers (a thread when jobs is 1).
``executor("dask://HOST:PORT", jobs)`` connects to that dask.distributed scheduler and uses its client's
concurrent.futures executor (``pip install -e .[dask]``); ``dask://local`` starts an in-process local cluster.
The workers import orientrack and read the data paths they are given, so they need the package installed and the
data at the same paths (a shared file system).
"""
from __future__ import annotations

import concurrent.futures as cf
import contextlib

from orientrack.data.model import InputError


@contextlib.contextmanager
def executor(spec: str | None, jobs: int = 1):
    """A concurrent.futures.Executor for ``spec`` ("" / "local": the local pool; "dask://HOST:PORT"; "dask://local")."""
    spec = (spec or "").strip()
    if spec in ("", "local"):
        jobs = max(1, int(jobs))
        with (cf.ProcessPoolExecutor if jobs > 1 else cf.ThreadPoolExecutor)(max_workers=jobs) as ex:
            yield ex
        return
    if not spec.startswith("dask://"):
        raise InputError(f"--executor {spec}: use dask://HOST:PORT, dask://local or leave it empty (local pool)")
    try:
        from distributed import Client
    except ImportError:
        raise InputError(f"--executor {spec}: needs dask.distributed (pip install -e .[dask])") from None
    where = spec[len("dask://"):]
    try:
        client = Client(processes=False, n_workers=1, threads_per_worker=max(1, int(jobs)), dashboard_address=":0") \
            if where == "local" else Client(f"tcp://{where}", timeout=10)
    except (OSError, TimeoutError, ValueError) as e:
        raise InputError(f"--executor {spec}: cannot reach the dask scheduler ({e})") from None
    try:
        with client.get_executor() as ex:
            yield ex
    finally:
        client.close()
