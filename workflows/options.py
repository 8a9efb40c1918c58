"""The options of the workflows that the command line and the Python API share: the
number of workers of a pool and the address of a dask scheduler. Each has one check
here, which ``selfprop sweep``/``reproduce``/``explore`` and :mod:`selfprop.api` call
before anything runs."""

from __future__ import annotations

import re
import socket
from typing import Any

from selfprop.errors import SceneError

#: most worker processes of one local pool: more than any machine's cores, far fewer
#: than would exhaust the process table
MAX_WORKERS = 4096
#: how long a scheduler may take to accept a connection before it counts as unreachable
SCHEDULER_PROBE_S = 3.0
_TCP_ADDRESS = re.compile(r"(?:tcp://)?(\[[^\]]+\]|[^:/\[\]]+):(\d{1,5})/?")


def check_workers(workers: Any, key: str = "workers") -> int | None:
    """``workers``: None (one per core) or an integer 1..MAX_WORKERS."""
    if workers is None:
        return None
    if isinstance(workers, bool) or not isinstance(workers, int):
        raise SceneError(key, workers, "must be a whole number of parallel runs", f"give e.g. {key} 2")
    if workers < 1:
        raise SceneError(key, workers, "must be >= 1", "give the number of parallel runs, or leave it out for one "
                         "per core")
    if workers > MAX_WORKERS:
        raise SceneError(key, workers, f"is more than {MAX_WORKERS} worker processes",
                         "give at most the number of cores, or leave it out for one per core")
    return workers


def check_scheduler(address: Any, key: str = "scheduler") -> str | None:
    """``scheduler``: None (the local pool) or the address of a dask.distributed scheduler
    that is installed and answers now. A TCP address is probed with one connection
    (SCHEDULER_PROBE_S at most), so a wrong address is one line at once instead of
    dask's 30 s wait and a traceback."""
    if address is None:
        return None
    if not isinstance(address, str) or not address or not address.isprintable():
        raise SceneError(key, address, "is not a scheduler address", "give tcp://HOST:PORT")
    try:
        import dask.distributed  # noqa: F401
    except ImportError:
        raise SceneError(key, address, "needs dask.distributed, which is not installed",
                         'install the extra: pip install "selfprop[cluster]", or drop it for the local pool') from None
    m = _TCP_ADDRESS.fullmatch(address)
    if m is None:
        if "://" in address:
            return address  # another transport (inproc, ucx, tls): dask checks it itself
        raise SceneError(key, address, "is not a scheduler address", "give tcp://HOST:PORT, e.g. tcp://node1:8786")
    host, port = m.group(1).strip("[]"), int(m.group(2))
    if not 0 < port < 65536:
        raise SceneError(key, address, f"has the port {port}, outside 1..65535", "give tcp://HOST:PORT")
    try:
        with socket.create_connection((host, port), timeout=SCHEDULER_PROBE_S):
            pass
    except TimeoutError:
        raise SceneError(key, address, f"does not answer within {SCHEDULER_PROBE_S:g} s",
                         "start the scheduler (dask scheduler) or give its address, or drop it for the local "
                         "pool") from None
    except OSError as exc:
        raise SceneError(key, address, f"cannot be reached ({exc.strerror or exc})",
                         "start the scheduler (dask scheduler) or give its address, or drop it for the local "
                         "pool") from None
    return address
