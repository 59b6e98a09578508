"""Robustness criteria with a reason (studies/criteria.py): the loader, the reason codes, and a
small stored study under the strict criteria and the file's.

The stored study, by hand (6 runs; the file's criteria: cross-track 3 m, no planing, no failed
allocation, saturation episodes at most 0.25 s, never stopped; strict: any unmet step fails):

======  =========================================  ==========================  =================
run     what happened                              file's criteria             strict
======  =========================================  ==========================  =================
0       clean                                      pass                        pass
1       20 saturated steps, longest 0.02 s         pass                        target_unmet
2       400 saturated steps, longest 0.40 s        saturation_episode          target_unmet
3       one failed allocation                      allocation_failed           allocation_failed, target_unmet
4       cross-track 3.5 m, 5 saturated steps       cross_track                 cross_track, target_unmet
5       stopped (validity), planing                stopped, planing            stopped, planing
======  =========================================  ==========================  =================

So 2/6 pass under the file's criteria and 1/6 under the strict ones; Wilson 95 % of 2/6:
centre (1/3 + z^2/12) / (1 + z^2/6) = 0.40876, half-width 0.29957: [0.0968, 0.7000].
"""

from __future__ import annotations

import math

import pytest

from supercav_casadi.studies import criteria as cr, robustness_report, uncertainty

SHIPPED = uncertainty.default_uncertainty_path().read_text()


def _load(tmp_path, text):
    p = tmp_path / "u.toml"
    p.write_text(text)
    return uncertainty.load_uncertainty(p)


def test_every_shipped_criterion_states_its_operational_reason():
    c = uncertainty.load_uncertainty().criteria
    assert set(c.sources) == set(cr.CRITERIA_KEYS) - {"max_unmet_steps"}
    assert all(len(s) > 40 for s in c.sources.values())
    assert "corridor" in c.sources["max_cross_track_m"] and "V dq T^2/2" in c.sources["max_saturation_episode_s"]


@pytest.mark.parametrize("old, new, match", [
    ("[criteria.max_saturation_episode_s]", "[criteria.max_saturation_s]",
     r"u.toml: \[criteria.max_saturation_s\]: unknown criterion"),
    ("[criteria.require_valid]\nvalue = true\n", "[criteria.require_valid]\nvalue = true\nunit = \"1\"\n",
     r"\[criteria.require_valid\] unit: unknown key"),
    ("value = 0.25\nsource = \"while", "value = 0.25\nsourc = \"while", r"\[criteria.max_saturation_episode_s\] sourc: unknown key"),
    ("[criteria.max_cross_track_m]\nvalue = 3.0\nsource = \"half-width",
     "[criteria.max_cross_track_m]\nvalue = 3.0\nsource = \"  \"\nxx = \"half-width",
     r"\[criteria.max_cross_track_m\] xx: unknown key"),
    ("value = 0.25\n", "value = -0.25\n", r"\[criteria.max_saturation_episode_s\] value: must be >= 0, got -0.25 \(in s\)"),
    ("[criteria.max_cross_track_m]\nvalue = 3.0", "[criteria.max_cross_track_m]\nvalue = \"3\"",
     r"\[criteria.max_cross_track_m\] value: must be a number, got '3'"),
])
def test_the_loader_refuses_naming_the_criterion(tmp_path, old, new, match):
    assert old in SHIPPED
    with pytest.raises(ValueError, match=match):
        _load(tmp_path, SHIPPED.replace(old, new, 1))


def test_a_criterion_without_a_source_is_refused(tmp_path):
    a = SHIPPED.index("[criteria.max_planing_fraction]")
    b = SHIPPED.index("[criteria.max_allocation_failures]")
    bare = SHIPPED[:a] + "[criteria.max_planing_fraction]\nvalue = 0.0\n\n" + SHIPPED[b:]
    with pytest.raises(ValueError, match=r"\[criteria.max_planing_fraction\] source: missing key \(the criterion's "
                                         r"operational reason"):
        _load(tmp_path, bare)
    empty = SHIPPED[:a] + "[criteria.max_planing_fraction]\nvalue = 0.0\nsource = \" \"\n\n" + SHIPPED[b:]
    with pytest.raises(ValueError, match=r"\[criteria.max_planing_fraction\] source: must not be empty"):
        _load(tmp_path, empty)
    # the old flat form (a bare number, no reason) is refused too
    flat = SHIPPED[:a] + "[criteria.max_planing_fraction]\n" + SHIPPED[b:]
    flat = flat.replace("[criteria]\n", "[criteria]\nmax_planing_fraction = 0.0\n", 1)
    with pytest.raises(ValueError, match=r"\[criteria.max_planing_fraction\]: must be a table"):
        _load(tmp_path, flat.replace("[criteria.max_planing_fraction]\n", "", 1))
    gone = SHIPPED[:a] + SHIPPED[b:]
    with pytest.raises(ValueError, match=r"\[criteria.max_planing_fraction\]: missing criterion"):
        _load(tmp_path, gone)


def _row(i, **kw):
    unc_names = ("m0", "sigma", "C_x0", "delta_r_max", "dist_amplitude", "noise_q")
    base = {"run": i, "seed": i, "params": dict.fromkeys(unc_names, float(i)), "passed": True, "reasons": [],
            "stopped": "", "error": "", "max_cross_track_m": 2.0, "planing_time_fraction": 0.0,
            "allocation_failures": 0, "saturated_steps": 0, "saturation_episodes": 0, "longest_saturation_s": 0.0,
            "saturation_time_s": 0.0, "wall_time_s": 0.1}
    return base | kw


STUDY = [
    _row(0),
    _row(1, saturated_steps=20, saturation_episodes=3, longest_saturation_s=0.02, saturation_time_s=0.02),
    _row(2, saturated_steps=400, saturation_episodes=1, longest_saturation_s=0.40, saturation_time_s=0.40),
    _row(3, allocation_failures=1, saturation_episodes=1, longest_saturation_s=0.001, saturation_time_s=0.001),
    _row(4, max_cross_track_m=3.5, saturated_steps=5, saturation_episodes=1, longest_saturation_s=0.005),
    _row(5, stopped="stopped at t = 3.1 s: the transom was immersed", planing_time_fraction=0.01),
]


def test_evaluate_gives_codes_under_both_criteria():
    c = uncertainty.load_uncertainty().criteria
    new = [cr.evaluate(r, c)[1] for r in STUDY]
    strict = [cr.evaluate(r, cr.STRICT)[1] for r in STUDY]
    assert new == [[], [], ["saturation_episode"], ["allocation_failed"], ["cross_track"], ["stopped", "planing"]]
    assert strict == [[], ["target_unmet"], ["target_unmet"], ["allocation_failed", "target_unmet"],
                      ["cross_track", "target_unmet"], ["stopped", "planing"]]
    assert all(code in cr.REASONS for codes in new + strict for code in codes)
    # a row of a study made before saturation and failure were told apart: its failures were unmet steps
    old = {"max_cross_track_m": 2.0, "planing_time_fraction": 0.0, "allocation_failures": 7, "stopped": ""}
    assert cr.evaluate(old, c) == (False, ["target_unmet"]) and cr.evaluate(old, cr.STRICT) == (False, ["target_unmet"])


def test_old_and_new_criteria_on_a_small_stored_study(tmp_path):
    from supercav_casadi.cli import text
    from supercav_casadi.studies import runfolder as rf
    from supercav_casadi.studies.summary import study_summary
    from supercav_casadi.studies.store import StudyStore

    unc = uncertainty.load_uncertainty()
    man = rf.manifest("robustness", {"runs": len(STUDY), "criteria": rf.jsonable(unc.criteria),
                                     "scenario": {"disturbance": "paper"},
                                     "uncertainty": {"distributions": rf.jsonable(list(unc.parameters))}})
    # the rows' own pass flags are wrong on purpose: the report recomputes from the metrics
    with StudyStore.open(tmp_path / "s", man) as st:
        for r in STUDY:
            st.append(r["run"], robustness_report.store_row(r | {"passed": False, "reasons": ["anything"]}))
    s = study_summary(tmp_path / "s")["summary"]
    assert (s["passed"], s["runs"]) == (2, 6)
    assert s["failure_reasons"] == {"allocation_failed": 1, "cross_track": 1, "planing": 1,
                                    "saturation_episode": 1, "stopped": 1}
    lo, hi = s["ci95_wilson"]
    z = 1.959963984540054
    centre = (1 / 3 + z * z / 12) / (1 + z * z / 6)
    half = z / (1 + z * z / 6) * math.sqrt((1 / 3) * (2 / 3) / 6 + z * z / 144)
    assert (lo, hi) == pytest.approx((centre - half, centre + half), abs=1e-12)
    assert (lo, hi) == pytest.approx((0.0968, 0.7000), abs=5e-5)
    st = s["strict"]
    assert (st["passed"], st["runs"]) == (1, 6)
    assert st["failure_reasons"] == {"allocation_failed": 1, "cross_track": 1, "planing": 1, "stopped": 1,
                                     "target_unmet": 4}
    # the criteria the manifest recorded come back with their reasons; both verdicts are printed
    assert s["criteria"]["sources"]["max_cross_track_m"].startswith("half-width of the corridor")
    t = text.report_text(study_summary(tmp_path / "s"))
    assert "2/6 runs pass" in t and "under the strict criteria (any unmet step fails): 1/6 pass" in t
    assert "target_unmet 4" in t and "saturation_episode 1" in t
    md = cr.report_markdown(s | {"maneuver": "path"})
    assert "| study (the uncertainty file's) | 2/6 | 0.333 | [0.097, 0.700] |" in md
    assert "| strict (any unmet step fails) | 1/6 | 0.167 |" in md
    assert "| `max_saturation_episode_s` | 0.25 | while the fins are saturated" in md
