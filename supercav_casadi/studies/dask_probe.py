"""Is an address a Dask scheduler that answers? (the ``--scheduler`` check before any work)

Dask's own connect timeout covers only the TCP connection, so a server that
accepts it and then says nothing would hang a study; :func:`probe_scheduler`
asks under our own deadline, through Dask's public API only (an asynchronous
``distributed.Client`` and its ``scheduler_info``). Dask is optional: it is
imported only here and only when a scheduler is given
(:func:`import_distributed`).
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
import threading
from urllib.parse import urlsplit

__all__ = ["CONNECT_TIMEOUT_S", "import_distributed", "probe_scheduler"]


def import_distributed():
    """The ``distributed`` package, or a one-line ValueError saying how to install it."""
    try:
        # deferred: an optional extra, imported only when used
        import distributed
    except ImportError:
        raise ValueError("--scheduler needs Dask: pip install 'supercav_casadi[cluster]' "
                         "(or pip install 'dask[distributed]')") from None
    return distributed


CONNECT_TIMEOUT_S = 20.0  # our own deadline to reach a scheduler address and hear it answer as Dask


def probe_scheduler(address: str, timeout: float | None = None) -> None:
    """Prove that ``address`` is a Dask scheduler that answers, within ``timeout`` seconds; else one-line ValueError.

    Dask's own connect timeout covers only the TCP connection: a server that
    accepts it and then says nothing (an HTTP server) hangs the client, and
    one that answers something else (a proxy's "400 Bad Request") is read as
    a frame length and ends in a huge allocation. So an asynchronous
    ``distributed.Client`` (public API) connects and asks ``scheduler_info``
    in a helper thread under our own deadline, and any exception of that
    exchange is the same refusal.
    """
    distributed = import_distributed()
    timeout = CONNECT_TIMEOUT_S if timeout is None else float(timeout)
    what = f"--scheduler {address}: not a Dask scheduler that answers"
    _refuse_unreachable(address, timeout, what)
    answer = {}

    def ask():
        async def identity():
            client = distributed.Client(address, asynchronous=True, timeout=f"{timeout:g}s", set_as_default=False)
            try:
                await client
                return client.scheduler_info()
            finally:  # closed here, not by its finaliser after the loop has gone (a RuntimeWarning at exit)
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(client.close(), 1.0)

        try:
            answer["identity"] = asyncio.run(asyncio.wait_for(identity(), timeout))
        except BaseException as exc:  # noqa: BLE001 - any failure of the exchange is "not a scheduler"
            answer["error"] = exc

    t = threading.Thread(target=ask, name="supercav-probe-scheduler", daemon=True)
    t.start()
    t.join(timeout + 2.0)
    if t.is_alive() or isinstance(answer.get("error"), (TimeoutError, asyncio.TimeoutError)):
        raise ValueError(f"{what} (no Dask reply within {timeout:g} s)")
    if "error" in answer:
        exc = answer["error"]
        first = (str(exc).splitlines() or [""])[0][:120]
        detail = f"{type(exc).__name__}: {first}" if first else type(exc).__name__
        if isinstance(exc, OSError):
            raise ValueError(f"{what} (cannot connect: {detail})")
        # e.g. a proxy's "HTTP/1.1 400" read as a Dask frame length: a MemoryError of exabytes
        raise ValueError(f"{what} (something answered, but not in Dask's protocol: {detail})")
    ident = answer.get("identity")
    if not isinstance(ident, dict) or ident.get("type") != "Scheduler":
        raise ValueError(f"{what} (it answered as {ident.get('type') if isinstance(ident, dict) else ident!r})")


def _refuse_unreachable(address: str, timeout: float, what: str) -> None:
    """A tcp:// address nothing listens on is refused at once (the Client would retry until its timeout)."""
    try:
        u = urlsplit(address)
        host, port = u.hostname, u.port
    except ValueError:
        return
    if u.scheme != "tcp" or not host or not port:
        return
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as exc:
        raise ValueError(f"{what} (cannot connect: {type(exc).__name__}: {str(exc)[:120]})") from None
