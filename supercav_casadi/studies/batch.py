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

Where the tasks run:

* ``scheduler=None``: as before Dask, ``workers`` local processes (default the
  number of CPUs; ``workers=1`` runs in this process). The workers are forked,
  ignore Ctrl-C (the parent stops them) and die with their parent (Linux
  ``PR_SET_PDEATHSIG``): no orphan, no BrokenPipe traceback.
* ``scheduler="local:N"``: a Dask ``LocalCluster`` of N worker processes, one
  thread each, made for this call and closed after it. A script calling it
  needs no ``if __name__ == "__main__":`` guard: the spawned workers do not
  re-import the script (:func:`_main_not_reimported`).
* ``scheduler="tcp://host:port"`` (any Dask address): an existing cluster.

Dask is optional (``pip install 'supercav_casadi[cluster]'``), imported only
when ``scheduler`` is given; without it a one-line ValueError says how to
install it. On Dask, ``make_worker`` is scattered once to every worker, every
task is submitted with ``retries`` (a task lost with its worker is run again
by the scheduler on another one, a result already received is never asked
again) and results stream back with ``as_completed``. Ctrl-C stops the
tasks and the cluster made for the call, and re-raises KeyboardInterrupt.

Compiled code on workers: :class:`LibraryBlob` carries a compiled library
(bytes, named by the content hash of its generated C) with the worker's
arguments; :meth:`LibraryBlob.install` writes it into the worker's own cache
(``$SUPERCAV_CACHE``, default ``~/.cache/supercav``) once, so a worker needs
the package but neither the checkout nor a C compiler. A worker whose
package generates other C (another version) does not find the library under
its hash and compiles its own, which needs a compiler there.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import os
import pickle
import signal
import sys
import threading
from pathlib import Path
from typing import Callable, Iterable

__all__ = ["run_batch", "LibraryBlob", "parse_scheduler", "check_scheduler", "TaskFailed"]

_LOCAL = threading.local()  # worker functions built in this process, by token (per thread)


class TaskFailed:
    """What a worker returns instead of a result when its task raised (the message, one line)."""

    def __init__(self, message: str):
        self.message = message


def parse_scheduler(text: str | None):
    """``None``, ``("local", N)`` or ``("address", text)``; ValueError naming --scheduler."""
    if text is None:
        return None
    if text.startswith("local:"):
        n = text.split(":", 1)[1]
        if not n.isdigit() or not 1 <= int(n) <= 1024:
            raise ValueError(f"--scheduler {text}: local:N needs a whole number of workers 1..1024")
        return ("local", int(n))
    if "://" not in text and ":" not in text:
        raise ValueError(f"--scheduler {text}: give local:N or the address of a Dask scheduler (tcp://host:port)")
    return ("address", text)


def check_scheduler(text: str | None) -> None:
    """Refuse a malformed --scheduler, or one given without Dask installed, in one line (before any work)."""
    if parse_scheduler(text) is not None:
        _import_distributed()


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


def _run_local(tasks, make_worker, on_result, on_error, workers):
    if workers == 1:
        fn = make_worker()
        for task_id, task in tasks:
            _deliver(task_id, _call(fn, task), on_result, on_error)
        return
    import multiprocessing as mp

    ctx = mp.get_context("fork") if hasattr(os, "fork") else mp.get_context()
    pool = ctx.Pool(workers, initializer=_pool_init, initargs=(os.getpid(), make_worker))
    try:
        for task_id, res in pool.imap_unordered(_pool_run, tasks):
            _deliver(task_id, res, on_result, on_error)
        pool.close()
    except BaseException:
        pool.terminate()
        raise
    finally:
        pool.join()


# ------------------------------------------------------------------ Dask
def _dask_run(token, make_worker, task):
    return _call(_worker_for(token, make_worker), task)


def _import_distributed():
    try:
        import distributed
    except ImportError:
        raise ValueError("--scheduler needs Dask: pip install 'supercav_casadi[cluster]' "
                         "(or pip install 'dask[distributed]')") from None
    return distributed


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


def _run_dask(tasks, make_worker, on_result, on_error, spec, retries, progress):
    if spec[0] == "local":
        with _main_not_reimported():
            return _run_dask_in(tasks, make_worker, on_result, on_error, spec, retries, progress)
    return _run_dask_in(tasks, make_worker, on_result, on_error, spec, retries, progress)


def _run_dask_in(tasks, make_worker, on_result, on_error, spec, retries, progress):
    import logging

    distributed = _import_distributed()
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
                                               dashboard_address=None, silence_logs=logging.CRITICAL)
        finally:
            if previous is not None:
                signal.signal(signal.SIGINT, previous)
        client = distributed.Client(cluster)
    else:
        try:
            client = distributed.Client(spec[1], timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise ValueError(f"--scheduler {spec[1]}: cannot reach the Dask scheduler ({exc})") from None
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
            res = f.result()
            _deliver(index[f.key], res, on_result, on_error)
            f.release()
    except BaseException:
        client.cancel(futures)
        raise
    finally:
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


class LibraryBlob:
    """A compiled library as bytes, to install in a worker's cache (see the module docstring)."""

    def __init__(self, path: str | Path):
        path = Path(path)
        self.name = path.name
        self.data = path.read_bytes()
        self.sha256 = hashlib.sha256(self.data).hexdigest()

    def install(self, folder: str | Path | None = None) -> Path:
        """Write the library into ``folder`` (default the worker's closed-loop cache) unless it is there."""
        from ..build import cache_dir
        from .runfolder import atomic_write_bytes

        folder = Path(folder) if folder is not None else cache_dir() / "closed_loop"
        folder.mkdir(parents=True, exist_ok=True)
        lib = folder / self.name
        if not (lib.exists() and hashlib.sha256(lib.read_bytes()).hexdigest() == self.sha256):
            atomic_write_bytes(lib, self.data)
        return lib
