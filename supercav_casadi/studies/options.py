"""How a study runs, apart from what it computes: :class:`RunOptions`.

A study's entry point (:func:`.circle.circle`, :func:`.sweep.sweep`,
:func:`.montecarlo.montecarlo`, :func:`.robustness.robustness`,
:func:`.envelope.envelope`, :func:`.reproduce.reproduce`, the benchmarks) takes
what it computes as its own arguments and how it runs as one
:class:`RunOptions`: none of these options changes a number of its result
(the workers and the scheduler are recorded in a batch study's summary, the
kept series decide which figures can be drawn).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from .series import MAX_SERIES, keep_series

__all__ = ["RunOptions"]


@dataclass(frozen=True)
class RunOptions:
    """How a study runs (``supercav <study> --out --fresh --workers --scheduler --build-dir
    --keep-series --max-series --no-figures``).

    Attributes
    ----------
    out : Path or None, the study folder (a run folder or a study store); None: the study keeps
        nothing on disk (only the envelope allows it)
    fresh : bool, start over in a folder that holds another configuration's study instead of
        refusing it
    workers : int or None, parallel worker processes of a batch study; 1: one after another in
        this process; None: the number of CPUs
    scheduler : str or None, ``local:N`` for a Dask LocalCluster, or a Dask scheduler's address;
        None: local processes (``workers``)
    build_dir : Path or None, where the fast path compiles; None: the per-user cache
    progress : callable or None, ``progress(message)`` hears every progress line; studies never print
    keep : str or None, the series policy of a batch study (:func:`.series.keep_series`: none,
        first, failed, first,failed, all); None: the study's own default (the sweep keeps all,
        its figures overlay them; the others first,failed)
    max_series : int, keep at most this many series in all, chosen by run id (0: no bound)
    figures : bool, draw the study's figures (its registry entry's, :mod:`.registry`)
    """

    out: Path | None = None
    fresh: bool = False
    workers: int | None = 1
    scheduler: str | None = None
    build_dir: str | Path | None = None
    progress: Callable[[str], None] | None = None
    keep: str | None = None
    max_series: int = MAX_SERIES
    figures: bool = True

    def __post_init__(self):
        if self.out is not None:
            object.__setattr__(self, "out", Path(self.out))
        w = self.workers
        if w is not None and (isinstance(w, bool) or not isinstance(w, int) or w < 1):
            raise ValueError(f"RunOptions: workers must be an integer >= 1 or None (the number of CPUs), got {w!r}")
        m = self.max_series
        if isinstance(m, bool) or not isinstance(m, int) or m < 0:
            raise ValueError(f"RunOptions: max_series must be an integer >= 0 (0: no bound), got {m!r}")
        if self.keep is not None:
            keep_series(self.keep, False, False)  # a bad policy is refused in one line, naming it

    def with_(self, **changes) -> RunOptions:
        """A copy with some options changed (``out`` of a sub-study, say); unknown names are refused."""
        bad = set(changes) - {f.name for f in dataclasses.fields(self)}
        if bad:
            raise ValueError(f"RunOptions: unknown option(s) {sorted(bad)}")
        return dataclasses.replace(self, **changes)

    def keep_or(self, default: str) -> str:
        """The series policy: ``keep``, else the study's ``default``."""
        return self.keep if self.keep is not None else default

    def folder(self, study: str) -> Path:
        """``out``, or ValueError naming the study that needs a folder."""
        if self.out is None:
            raise ValueError(f"{study}: RunOptions.out is None; the study needs a folder to write to")
        return self.out

    def say(self, msg: str) -> None:
        """Tell ``progress`` (when there is one)."""
        if self.progress:
            self.progress(msg)
