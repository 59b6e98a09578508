"""The actuator bisection's verdict (studies/tune_verdict.py): a step's success count, Wilson
lower end against the required probability and the bracket, by hand; and the search
(``min_actuator``) and ``supercav report`` of its store (``actuator_summary``) agree on made-up
rows, whatever the pattern of passes (no simulation: a runner that stores rows it makes up)."""

from __future__ import annotations

import json
import math

import pytest

from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies.options import RunOptions
from supercav_casadi.studies.summary import study_summary
from supercav_casadi.studies.tune_actuator import Search, min_actuator
from supercav_casadi.studies.tune_space import DesignSpace
from supercav_casadi.studies.tune_verdict import bracket_of, step_verdict
from supercav_casadi.studies.uncertainty import load_uncertainty

Z = 1.959963984540054  # the two-sided 95 % normal quantile


def _wilson_low(k: int, n: int) -> float:
    """Wilson's lower end, written out: (p + z^2/2n - z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)."""
    p = k / n
    return (p + Z**2 / (2 * n) - Z * math.sqrt(p * (1 - p) / n + Z**2 / (4 * n * n))) / (1 + Z**2 / n)


def _rows(n: int, fails: int, why=("saturation",)) -> list[dict]:
    return [{"passed": i >= fails, "reasons": [] if i >= fails else list(why)} for i in range(n)]


def test_a_step_holds_with_one_failure_in_120_and_not_with_two():
    """The module docstring of tune_actuator: 119/120 has lower end 0.954 (holds at 0.95), 118/120
    0.941 (does not); the reasons are counted over the failed rows."""
    one = step_verdict(3, 16.5, _rows(120, 1), 120, 0.95)
    two = step_verdict(3, 16.0, _rows(120, 2, ("saturation", "cross_track")), 120, 0.95)
    assert one["ci95_wilson"][0] == pytest.approx(_wilson_low(119, 120), abs=1e-12) == pytest.approx(0.954, abs=5e-4)
    assert two["ci95_wilson"][0] == pytest.approx(_wilson_low(118, 120), abs=1e-12) == pytest.approx(0.941, abs=5e-4)
    assert one["holds"] and not two["holds"]
    assert (one["passed"], one["runs"], one["step"], one["value"]) == (119, 120, 3, 16.5)
    assert two["reasons"] == {"cross_track": 2, "saturation": 2} and one["reasons"] == {"saturation": 1}


def test_an_incomplete_step_never_holds_and_gives_no_end_of_the_bracket():
    """All 5 of 120 rows passing: not a holding step (its Wilson interval is of the 5 found)."""
    s = step_verdict(0, 20.0, _rows(5, 0), 120, 0.1)
    assert s["runs"] == 5 and s["passed"] == 5 and not s["holds"]
    assert s["ci95_wilson"][0] == pytest.approx(_wilson_low(5, 5), abs=1e-12)
    steps = [{"value": 30.0, "holds": True}, {"value": 14.0, "holds": False},
             {"value": 18.0, "holds": False, "complete": False}, {"value": 22.0, "holds": True}]
    assert bracket_of(steps) == [14.0, 22.0]  # the incomplete 18 is not the failing end
    assert bracket_of(steps[:1]) == [None, 30.0] and bracket_of(steps[1:2]) == [14.0, None]
    assert bracket_of([]) == [None, None]
    # a failing limit above the lowest holding one is not an end (a non-monotone pattern)
    assert bracket_of([{"value": 20.0, "holds": True}, {"value": 25.0, "holds": False},
                       {"value": 15.0, "holds": False}]) == [15.0, 20.0]


class _MadeUp:
    """A runner of the bisection of delta_r_max over [14, 30] deg whose rows are made up: at a
    limit v, the first ``fails(v)`` of the step's runs fail (with made-up reasons), stored as a
    robustness row is (``params.<name>``, the reasons as JSON)."""

    def __init__(self, model, fails):
        self.space = DesignSpace(("delta_r_max",), (14.0,), (30.0,), (25.0,))
        self.sampled = self.unc = load_uncertainty()
        self.model, self.known = model, False
        self.scenario = load_scenario(duration=1.0)
        self.fails = fails

    def tasks(self, first, samples, seeds, design):
        return [(first + i, int(s), float(design[0])) for i, s in enumerate(seeds)]

    def run(self, store, name, tasks, total):
        rows, done = {}, store.done_ids()
        for k, (i, _, v) in enumerate(tasks):
            bad = k < self.fails(v)
            why = (["saturation", "cross_track"] if k % 2 else ["saturation"]) if bad else []
            rows[i] = {"passed": not bad, "reasons": why, "params": {"delta_r_max": v}}
            if i not in done:
                store.append(i, {"passed": not bad, "reasons": json.dumps(why), "params.delta_r_max": v})
        return rows


# at 10 runs a step and 0.55 required: 10/10 (lower end 0.72) and 9/10 (0.60) hold, 8/10 (0.49) does not
PATTERNS = {
    "bracketed": lambda v: 0 if v >= 21.0 else 1 if v >= 19.0 else 2 + int(v) % 3,
    "non-monotone": lambda v: 0 if v >= 25.0 else 3 if v >= 22.5 else 1 if v >= 19.0 else 2,
    "high-end-fails": lambda v: 4,
    "low-end-holds": lambda v: 0,
}


@pytest.mark.parametrize("pattern", list(PATTERNS))
def test_the_search_and_the_report_of_its_store_give_the_same_verdict(pattern, model, tmp_path):
    res = min_actuator(_MadeUp(model, PATTERNS[pattern]), Search(10, success=0.55, tol=0.5), 7, tmp_path / "a",
                       RunOptions(tmp_path, workers=1))
    rep = study_summary(tmp_path / "a")["summary"]
    keys = ("step", "value", "passed", "runs", "ci95_wilson", "holds", "reasons")
    assert [{k: s[k] for k in keys} for s in rep["steps"]] == [{k: s[k] for k in keys} for s in res["steps"]]
    assert all(s["complete"] for s in rep["steps"])
    assert rep["bracket"] == res["bracket"] and rep["minimum"] == res["minimum"]
    lo, hi = res["bracket"]
    assert {"bracketed": lo is not None and hi is not None and hi - lo <= 0.5, "non-monotone": None not in (lo, hi),
            "high-end-fails": res["bracket"] == [30.0, None], "low-end-holds": res["bracket"] == [None, 14.0]}[pattern]
    for s in res["steps"]:  # each step's verdict is Wilson's lower end of its count against 0.55
        assert s["holds"] == (_wilson_low(s["passed"], 10) >= 0.55) == (s["passed"] >= 9)
