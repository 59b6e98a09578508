"""One executor for batch studies: local processes, a Dask LocalCluster or a Dask cluster.

``run_batch(tasks, make_worker, on_result, workers=None, scheduler=None, progress=None, retries=3, on_error=None)``

* ``tasks``: ``(task_id, task)`` pairs; ``task`` is any picklable argument.
* ``make_worker``: a picklable callable (a module-level class instance or a
  :func:`functools.partial` of a module-level function) returning the worker
  function ``worker(task) -> result``. It is called once per process (per
  thread on a Dask worker with several threads), so a worker builds its closed
  loop and loads its compiled library once, not once per task.
* ``on_result(task_id, result)``: called in this process (the client) as each
  task finishes, in the order they finish; only the client writes the study
  store, so a lost worker loses no finished run.
* ``on_error(task_id, message)``: a task that raised; default: raise
  RuntimeError (after the tasks in flight are stopped).
* A worker that dies with tasks in flight (a local process killed, or every
  Dask worker gone so that the scheduler cancels the tasks) raises
  :class:`WorkersLost` (a RuntimeError, one line: the CLI exits 3) after the
  other tasks are stopped; what ``on_result`` received is kept, so the study resumes.

Where the tasks run:

* ``scheduler=None``: as before Dask, ``workers`` local processes (default the
  number of CPUs; ``workers=1`` runs in this process), a
  ``concurrent.futures.ProcessPoolExecutor``. The workers are forked on
  Linux and spawned elsewhere (:func:`start_method`; a spawned worker
  unpickles ``make_worker`` and builds its own loop), ignore Ctrl-C (the parent stops them) and die with their parent (Linux
  ``PR_SET_PDEATHSIG``): no orphan, no BrokenPipe traceback.
* ``scheduler="local:N"``: a Dask ``LocalCluster`` of N worker processes, one
  thread each, made for this call and closed after it; N above the CPUs this
  process may use is refused (ValueError naming --scheduler and the count). A script calling it
  needs no ``if __name__ == "__main__":`` guard: the spawned workers do not
  re-import the script (:func:`_main_not_reimported`). Its dashboard's address
  (or, without bokeh, that it has none) goes to ``progress``.
* ``scheduler="tcp://host:port"`` (any Dask address): an existing cluster,
  first proved to answer as a Dask scheduler within :data:`CONNECT_TIMEOUT_S`
  (:func:`probe_scheduler`), else a one-line ValueError.
* ``scheduler=client`` (Python API): a ``distributed.Client`` of the caller's,
  used as it is and left open.

Dask is optional (``pip install 'supercav_casadi[cluster]'``), imported only
when ``scheduler`` is given; without it a one-line ValueError says how to
install it. On Dask, ``make_worker`` is scattered once to every worker, every
task is submitted with ``retries`` (a task lost with its worker is run again
by the scheduler on another one, a result already received is never asked
again) and results stream back with ``as_completed``. Ctrl-C stops the
tasks and the cluster made for the call, and re-raises KeyboardInterrupt.

Compiled code on workers: :class:`LibraryBlob` carries a compiled library
(bytes, named by the content hash of its generated C, and its build record)
with the worker's arguments; :meth:`LibraryBlob.install` checks the bytes
against the record and writes both into the worker's own private cache
(``$SUPERCAV_CACHE``, default ``~/.cache/supercav``) once, so a worker needs
the package but neither the checkout nor a C compiler. A worker whose
package generates other C (another version) does not find the library under
its hash and compiles its own, which needs a compiler there.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import ctypes
import hashlib
import importlib.util
import logging
import multiprocessing as mp
import os
import pickle
import signal
import sys
import threading
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Callable, Iterable

from .dask_probe import CONNECT_TIMEOUT_S, import_distributed, probe_scheduler
from .library_blob import LibraryBlob

__all__ = ["run_batch", "LibraryBlob", "parse_scheduler", "check_scheduler", "TaskFailed", "WorkersLost",
           "start_method", "scheduler_label"]

_LOCAL = threading.local()  # worker functions built in this process, by token (per thread)


class TaskFailed:
    """What a worker returns instead of a result when its task raised (the message, one line)."""

    def __init__(self, message: str):
        self.message = message


def parse_scheduler(text):
    """``None``, ``("local", N)``, ``("address", text)`` or, for a ``distributed.Client`` (Python API),
    ``("client", client)``; ValueError naming --scheduler."""
    if text is None:
        return None
    if not isinstance(text, str):
        if callable(getattr(text, "submit", None)) and callable(getattr(text, "scatter", None)):
            return ("client", text)
        raise ValueError(f"--scheduler: give local:N, a Dask scheduler's address or a distributed.Client, "
                         f"got {type(text).__name__}")
    if text.startswith("local:"):
        n = text.split(":", 1)[1]
        if not n.isdigit() or int(n) < 1:
            raise ValueError(f"--scheduler {text}: local:N needs a whole number of workers, at least 1")
        cpus = _cpu_count()
        if int(n) > cpus:
            raise ValueError(f"--scheduler {text}: this machine has {cpus} CPU(s); local:N takes at most {cpus} "
                             "workers (more processes than CPUs only compete for them; give the address of a "
                             "cluster for more)")
        return ("local", int(n))
    if "://" not in text and ":" not in text:
        raise ValueError(f"--scheduler {text}: give local:N or the address of a Dask scheduler (tcp://host:port)")
    return ("address", text)


def scheduler_label(scheduler) -> str | None:
    """How a study's summary names where it ran: the ``--scheduler`` text, or a Client's scheduler address."""
    if scheduler is None or isinstance(scheduler, str):
        return scheduler
    try:
        return f"client of {scheduler.scheduler_info()['address']}"
    except Exception:  # noqa: BLE001 - a label, never a failure of the study
        return f"client {type(scheduler).__name__}"


def _cpu_count() -> int:
    """The CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def check_scheduler(text: str | None) -> None:
    """Refuse a malformed --scheduler, one given without Dask installed, or an address that is not a Dask
    scheduler answering within :data:`CONNECT_TIMEOUT_S`, in one line (before any work)."""
    spec = parse_scheduler(text)
    if spec is not None:
        import_distributed()
        if spec[0] == "address":
            probe_scheduler(spec[1])


def _token(make_worker) -> str:
    return hashlib.sha1(pickle.dumps(make_worker)).hexdigest()


def _worker_for(token: str, make_worker):
    cache = getattr(_LOCAL, "workers", None)
    if cache is None:
        cache = _LOCAL.workers = {}
    if token not in cache:
        cache.clear()  # one study at a time per thread
        cache[token] = make_worker()
    return cache[token]


def _call(fn, task):
    try:
        return fn(task)
    except KeyboardInterrupt:
        raise
    except Exception as exc:  # one failed task never ends the study
        first = (str(exc).splitlines() or [""])[0][:300]
        return TaskFailed(f"{type(exc).__name__}: {first}")


# ------------------------------------------------------------------ local processes
def _die_with_parent(parent: int) -> None:
    """Linux: the kernel kills this worker when its parent dies (no orphan, no BrokenPipe traceback)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:  # the parent died before prctl
        os._exit(0)


_POOL_WORKER = None


def _pool_init(parent, make_worker):
    global _POOL_WORKER
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    _die_with_parent(parent)
    _POOL_WORKER = make_worker()


def _pool_run(item):
    task_id, task = item
    return task_id, _call(_POOL_WORKER, task)


def _deliver(task_id, res, on_result, on_error):
    if isinstance(res, TaskFailed):
        on_error(task_id, res.message)
    else:
        on_result(task_id, res)


def _raise_error(task_id, message):
    raise RuntimeError(f"task {task_id!r} failed: {message}")


class WorkersLost(RuntimeError):
    """The workers died with tasks in flight (killed, out of memory, every Dask worker gone): the
    results already received are kept; the study is resumable (the CLI exits 3)."""


def _lost(where: str, exc: BaseException) -> WorkersLost:
    first = (str(exc).splitlines() or [""])[0][:160]
    return WorkersLost(f"{where} ({type(exc).__name__}{': ' + first if first else ''}); the finished runs are "
                       "kept: run the same command again to resume")


def _run_local(tasks, make_worker, on_result, on_error, workers):
    if workers == 1:
        fn = make_worker()
        for task_id, task in tasks:
            _deliver(task_id, _call(fn, task), on_result, on_error)
        return
    # a process pool that says when a worker dies (multiprocessing.Pool would wait forever for its task)
    method = start_method()
    pool = ProcessPoolExecutor(workers, mp_context=mp.get_context(method), initializer=_pool_init,
                               initargs=(os.getpid(), make_worker))
    with contextlib.nullcontext() if method == "fork" else _main_not_reimported():
        _drain_pool(pool, tasks, on_result, on_error)


def start_method() -> str:
    """The local pool's start method: ``fork`` on Linux (the workers inherit ``make_worker``, a closed
    loop already built, instead of unpickling and rebuilding it); ``spawn`` elsewhere, where CPython
    deems forking a process with threads unsafe (macOS) or cannot fork (Windows)."""
    return "fork" if sys.platform.startswith("linux") else "spawn"


def _drain_pool(pool, tasks, on_result, on_error):
    try:
        pending = {pool.submit(_pool_run, item) for item in tasks}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                try:
                    task_id, res = f.result()
                except BrokenProcessPool as exc:
                    raise _lost(f"a local worker process died with {len(pending) + 1} task(s) unfinished "
                                "(killed, or out of memory?)", exc) from None
                _deliver(task_id, res, on_result, on_error)
        pool.shutdown(wait=True)
    except BaseException:
        procs = list((getattr(pool, "_processes", None) or {}).values())
        for p in procs:  # stop the tasks in flight now (Ctrl-C, a full disk, a lost worker)
            try:
                p.kill()
            except (OSError, AttributeError):
                pass
        for p in procs:
            try:
                p.join(5.0)
            except (OSError, AttributeError, AssertionError):
                pass
        # A worker killed while it wrote a result leaves half a message in the result pipe, and
        # the pool's manager thread blocks reading the rest, so shutdown(wait=True) would wait
        # forever. With every worker dead, closing the parent's write end of that pipe (the only
        # one left) turns the blocked read into end-of-file: the thread sees a broken pool and exits.
        writer = getattr(getattr(pool, "_result_queue", None), "_writer", None)
        if writer is not None:
            try:
                writer.close()
            except OSError:
                pass
        pool.shutdown(wait=True, cancel_futures=True)
        raise


# ------------------------------------------------------------------ Dask
def _dask_run(token, make_worker, task):
    return _call(_worker_for(token, make_worker), task)


@contextlib.contextmanager
def _main_not_reimported():
    """Keep the caller's ``__main__`` out of the LocalCluster's spawned worker processes.

    Python's "spawn" start method (Dask's default) re-imports the parent's main
    script in every new process. A script that calls a study with
    ``scheduler="local:N"`` without an ``if __name__ == "__main__":`` guard
    would then start the study again inside each worker, and the cluster fails
    with "Nanny failed to start". Our tasks and workers are functions and
    classes of this package, so the workers never need the script: while the
    cluster lives (a Nanny restarting a killed worker spawns again), the main
    module shows no ``__file__`` and no ``__spec__``, which is what multiprocessing
    reads to decide to re-import it. Both are restored afterwards.
    """
    main = sys.modules.get("__main__")
    saved = {k: main.__dict__[k] for k in ("__file__", "__spec__") if main is not None and k in main.__dict__}
    try:
        for k in saved:
            if k == "__file__":
                del main.__file__
            else:
                main.__spec__ = None
        yield
    finally:
        for k, v in saved.items():
            setattr(main, k, v)


def _lost_types(distributed) -> tuple:
    """What a future raises when the cluster, not the task, failed (cancelled, its workers killed)."""
    kinds = [concurrent.futures.CancelledError, asyncio.CancelledError, OSError]
    for mod, name in (("distributed.client", "FutureCancelledError"), ("distributed.scheduler", "KilledWorker"),
                      ("distributed.comm.core", "CommClosedError")):
        kind = getattr(sys.modules.get(mod), name, None)
        if isinstance(kind, type):
            kinds.append(kind)
    return tuple(kinds)


def _dashboard(cluster) -> str:
    """One line on the LocalCluster's dashboard: its address, or why there is none."""
    if importlib.util.find_spec("bokeh") is None:
        return "Dask dashboard: none (bokeh is not installed; pip install bokeh for one)"
    return f"Dask dashboard: {cluster.dashboard_link}"


def _run_dask(tasks, make_worker, on_result, on_error, spec, retries, progress):
    with _main_not_reimported() if spec[0] == "local" else contextlib.nullcontext():
        return _run_dask_in(tasks, make_worker, on_result, on_error, spec, retries, progress)


def _run_dask_in(tasks, make_worker, on_result, on_error, spec, retries, progress):
    distributed = import_distributed()
    cluster = None
    if spec[0] == "local":
        if progress:
            progress(f"starting a Dask LocalCluster of {spec[1]} worker process(es)")
        # the worker processes inherit an ignored SIGINT: Ctrl-C (sent to the whole process
        # group) is the client's to handle, and they print no KeyboardInterrupt traceback
        try:
            previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
        except ValueError:  # not the main thread: leave the handlers alone
            previous = None
        try:
            cluster = distributed.LocalCluster(n_workers=spec[1], threads_per_worker=1, processes=True,
                                               dashboard_address="127.0.0.1:0", silence_logs=logging.CRITICAL)
        finally:
            if previous is not None:
                signal.signal(signal.SIGINT, previous)
        client = distributed.Client(cluster)
        if progress:
            progress(_dashboard(cluster))
    elif spec[0] == "client":
        client = spec[1]  # the caller's: used, not closed
    else:
        probe_scheduler(spec[1])
        try:
            client = distributed.Client(spec[1], timeout=f"{CONNECT_TIMEOUT_S:g}s")
        except Exception as exc:  # noqa: BLE001 - the probe passed; a failure now is still one line
            first = (str(exc).splitlines() or [""])[0][:200]
            raise ValueError(f"--scheduler {spec[1]}: cannot connect to the Dask scheduler "
                             f"({type(exc).__name__}: {first})") from None
    futures = []
    try:
        token = _token(make_worker)
        [mw] = client.scatter([make_worker], broadcast=True, hash=False)
        index = {}
        for task_id, task in tasks:
            f = client.submit(_dask_run, token, mw, task, key=f"supercav-{token[:12]}-{task_id}", pure=False,
                              retries=retries)
            index[f.key] = task_id
            futures.append(f)
        for f in distributed.as_completed(futures):
            try:
                res = f.result()  # a task's own errors come back as TaskFailed (_call): this is the cluster's
            except Exception as exc:  # noqa: BLE001 - e.g. FutureCancelledError once every worker is killed
                if isinstance(exc, _lost_types(distributed)):
                    raise _lost(f"the Dask cluster lost task {index[f.key]!r} (its workers died or left)",
                                exc) from None
                first = (str(exc).splitlines() or [""])[0][:160]
                raise RuntimeError(f"task {index[f.key]!r} could not start on its Dask worker "
                                   f"({type(exc).__name__}: {first})") from None
            _deliver(index[f.key], res, on_result, on_error)
            f.release()
    except BaseException:
        client.cancel(futures)
        raise
    finally:
        if spec[0] != "client":
            client.close()
        if cluster is not None:
            cluster.close()


def run_batch(tasks: Iterable, make_worker: Callable, on_result: Callable, workers: int | None = None,
              scheduler: str | None = None, progress: Callable[[str], None] | None = None, retries: int = 3,
              on_error: Callable | None = None) -> None:
    """Run ``tasks`` (``(task_id, task)`` pairs) and hand each result to ``on_result``; see the module docstring."""
    tasks = list(tasks)
    on_error = on_error or _raise_error
    spec = parse_scheduler(scheduler)
    if not tasks:
        return
    if spec is None:
        n = max(1, min(workers or (os.cpu_count() or 1), len(tasks)))
        _run_local(tasks, make_worker, on_result, on_error, n)
    else:
        _run_dask(tasks, make_worker, on_result, on_error, spec, retries, progress)
