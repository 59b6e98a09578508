"""Which runs of a batch study keep their full time series: the policy of ``--keep-series``
(:data:`KEEP_SERIES`, :func:`keep_series`) within the bound of ``--max-series``
(:data:`MAX_SERIES`, :func:`check_max_series`), chosen by run id only (:class:`SeriesPlan`),
and what a worker is asked about a run's series (:data:`SERIES_YES`, :func:`wants_series`).
The store that keeps them is :mod:`.store`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["KEEP_SERIES", "MAX_SERIES", "SERIES_YES", "SERIES_NO", "SERIES_IF_FAILED", "check_max_series",
           "wants_series", "keep_series", "SeriesPlan"]

KEEP_SERIES = ("none", "first", "failed", "first,failed", "all")

#: The default bound on the kept series of a study (``--max-series``). A kept series of the
#: Section 4.3 path is about 10 MB and a row about 0.8 kB, so a 10,000-run study with the default
#: ``first,failed`` keeps 10,000 x 0.8 kB + 10 x 10 MB = about 110 MB, within the 200 MB target
#: with 90 MB to spare, however many runs fail.
MAX_SERIES = 10

#: What a worker is asked about a run's series (the last element of a study's task).
SERIES_YES, SERIES_NO, SERIES_IF_FAILED = "yes", "no", "if-failed"


def check_max_series(n) -> int:
    """``--max-series``: a whole number >= 0 (0: no bound); anything else is refused in one line."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"--max-series {n!r}: a whole number >= 0 (the most series a study keeps; 0: no bound)")
    return int(n)


def wants_series(mode: str, failed: bool) -> bool:
    """Whether a worker returns a run's series, asked ``mode`` (:data:`SERIES_YES`, ...)."""
    if mode == SERIES_IF_FAILED:
        return bool(failed)
    if mode in (SERIES_YES, SERIES_NO):
        return mode == SERIES_YES
    raise ValueError(f"series mode {mode!r}: one of {SERIES_YES!r}, {SERIES_NO!r}, {SERIES_IF_FAILED!r}")


def keep_series(policy: str, first: bool, failed: bool) -> bool:
    """Whether a run's series is kept under ``policy`` (one of :data:`KEEP_SERIES`)."""
    if policy not in KEEP_SERIES:
        raise ValueError(f"--keep-series {policy!r}: choose one of {', '.join(KEEP_SERIES)}")
    parts = set(policy.split(","))
    return policy == "all" or (first and "first" in parts) or (failed and "failed" in parts)


@dataclass(frozen=True)
class SeriesPlan:
    """Which runs of a study keep their full time series: ``keep`` (:data:`KEEP_SERIES`) within
    ``max_series`` series in all (0: no bound).

    The kept runs depend on the run ids and the rows only (never on the order
    runs finish in, the worker count or the scheduler):

    * ``first``: run 0; ``all``: runs ``0 .. max_series - 1``; these are known
      before any run and their series come with their rows (:meth:`phase1`);
    * ``failed``: the failed runs with the smallest run ids, as many as the
      bound leaves (``first,failed``: run 0 and the ``max_series - 1`` failed
      runs with the smallest ids other than 0). They are only known once every
      row is in: the study then re-runs them asking for their series (the loop
      is deterministic; the re-run's row must equal the stored one,
      :class:`.store.SeriesMismatch`) and adds them (:meth:`.store.StudyStore.add_series`);
    * with no bound (``max_series = 0``) ``failed`` keeps every failed run's
      series as it finishes (no re-run) and ``all`` every run's.

    A resume never removes a kept series: resuming with a larger bound adds series.
    """

    keep: str = "first,failed"
    max_series: int = MAX_SERIES

    def __post_init__(self):
        keep_series(self.keep, False, False)
        check_max_series(self.max_series)

    @property
    def _parts(self) -> set:
        return set(self.keep.split(","))

    def phase1(self, run_id) -> str:
        """What a run's task asks of its series when it first runs (:data:`SERIES_YES`, ...)."""
        n = self.max_series
        if self.keep == "all":
            return SERIES_YES if n == 0 or (isinstance(run_id, int) and run_id < n) else SERIES_NO
        if "first" in self._parts and run_id == 0:
            return SERIES_YES
        if "failed" in self._parts and n == 0:
            return SERIES_IF_FAILED
        return SERIES_NO

    def chosen(self, runs: int, failed_ids) -> list:
        """The ids of ``range(runs)`` that keep a series once every row is in (sorted);
        ``failed_ids``: the runs that failed and have a series to keep."""
        known = [i for i in range(runs) if self.phase1(i) == SERIES_YES]
        if "failed" not in self._parts:
            return known
        have = set(known)
        failed = sorted(i for i in set(failed_ids) if i not in have and 0 <= i < runs)
        if self.max_series:
            failed = failed[:max(0, self.max_series - len(known))]
        return sorted(have.union(failed))
