"""The worked examples of docs/extending.md, extracted and run, so the guide cannot drift from the code.

A block is a fenced ``python`` (or ``toml``) block right after a ``<!-- example: NAME -->`` line.
Each runs in a fresh namespace; the checks below read what it defined. The control law is two
files and a scenario table (its module written into ``control/``, its entry added to the law
registry, the table appended to a scenario file) and flies a turn; its check carries its own hand
computation (M_h = J_yy K_p e_q, F_h = -m u psi_d-dot); the figure example's drawn line is
compared with the run's series.
"""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest

GUIDE = Path(__file__).resolve().parents[1] / "docs" / "extending.md"
BLOCK = re.compile(r"<!-- example: ([\w-]+) -->\n```(?:python|toml)\n(.*?)```", re.S)
EXPECTED = {"python-use", "control-law", "control-law-registry", "control-law-toml", "control-law-check", "figure",
            "study-module", "study-figures", "study-registry"}


def examples(text: str) -> dict[str, str]:
    """``{name: code}`` of the marked blocks; a name used twice is an error."""
    found: dict[str, str] = {}
    for name, code in BLOCK.findall(text):
        if name in found:
            raise ValueError(f"example {name!r} is defined twice")
        found[name] = code
    return found


def run_example(name: str) -> dict:
    ns: dict = {"__name__": f"docs_example_{name.replace('-', '_')}"}
    exec(compile(examples(GUIDE.read_text(encoding="utf-8"))[name], f"{GUIDE.name}:{name}", "exec"), ns)
    return ns


def test_the_guide_has_its_examples():
    assert set(examples(GUIDE.read_text(encoding="utf-8"))) == EXPECTED


def test_the_extraction_finds_marked_blocks_only():
    text = ("<!-- example: a -->\n```python\nx = 1\n```\n"
            "```python\nnot = marked\n```\n<!-- example: b -->\n```python\ny = 2\n```\n")
    assert examples(text) == {"a": "x = 1\n", "b": "y = 2\n"}
    with pytest.raises(ValueError, match="'a' is defined twice"):
        examples(text + "<!-- example: a -->\n```python\nz = 3\n```\n")


def test_python_use_example_runs_a_turn():
    ns = run_example("python-use")
    res = ns["res"]
    assert res.t[-1] == pytest.approx(0.2)
    assert np.all(np.isfinite(res.x))
    assert float(ns["f"]["thrust"]) > 0.0  # thrust holds the speed against the drag


@pytest.fixture
def yaw_p_law(tmp_path, monkeypatch):
    """The worked law's module written where the package finds it (``control/``, here on an extra
    search path) and its entry in the law registry."""
    import sys

    import supercav_casadi.control as control_pkg
    from supercav_casadi.control import registry

    (tmp_path / "control").mkdir()
    (tmp_path / "control" / "yaw_p.py").write_text(examples(GUIDE.read_text(encoding="utf-8"))["control-law"])
    monkeypatch.setattr(control_pkg, "__path__", [*control_pkg.__path__, str(tmp_path / "control")])
    entry = run_example("control-law-registry")["YAW_P"]
    monkeypatch.setitem(registry.LAWS, "yaw_p", entry)
    yield entry
    sys.modules.pop("supercav_casadi.control.yaw_p", None)


def test_control_law_example_matches_the_pid_law_without_i_and_d(yaw_p_law):
    """The example's asserts are its hand computation; here it is also the library's PID with
    K_i = K_d = 0 (same M_h and F_h), and its longitudinal forces are the paper's."""
    import casadi as ca

    from supercav_casadi.control.gains import PIDGains, SMCGains
    from supercav_casadi.control.laws import PIDController

    ns = run_example("control-law-check")
    ctx = ns["ctx"]
    pid = PIDController(PIDGains(K_p=10.0, K_i=0.0, K_d=0.0), SMCGains())
    tau_pid, _, _ = pid.law(ctx, ca.DM.zeros(2))  # K_i = K_d = 0: its integral and filter states do not enter
    np.testing.assert_allclose(np.array(ns["tau_d"]).ravel(), np.array(tau_pid).ravel(), rtol=1e-12)
    assert ns["diag"].keys() >= {"S_psi", "S_theta", "e_w", "e_q", "D_q_hat", "D_w_hat"}
    assert ns["law"].state_layout.size == ns["zdot"].numel() == 0


def test_the_worked_law_is_a_kind_a_scenario_table_a_turn_and_a_cli_choice(yaw_p_law, tmp_path, capsys):
    """Two files and a table, no other edit: the scenario file takes ``[yaw_p]`` (an unknown key in
    it is refused naming it), the closed loop flies the kind, the legend names it, the CLI offers it.
    0.2 s of a 20 deg/s turn from straight flight: the moment law makes e_q-dot = -K_p e_q, so
    q = Omega (1 - exp(-K_p t)): 18.36 and 19.87 deg/s at 0.1 and 0.2 s for the file's K_p = 25 1/s
    (measured 18.41 and 19.87)."""
    import math

    from supercav_casadi.cli import main
    from supercav_casadi.model import VehicleModel
    from supercav_casadi.plotting.run import controller_name
    from supercav_casadi.schema import SchemaError
    from supercav_casadi.simulation.runner import SimOptions, simulate
    from supercav_casadi.simulation.scenario import default_scenario_path, load_scenario

    table = examples(GUIDE.read_text(encoding="utf-8"))["control-law-toml"]
    f = tmp_path / "yaw_p.toml"
    f.write_text(default_scenario_path().read_text() + "\n" + table)
    sc = load_scenario(f, controller="yaw_p", yaw_rate=math.radians(20.0), duration=0.2)
    assert sc.gains_of("yaw_p").K_p == 25.0 and load_scenario().gains_of("yaw_p").K_p == 30.0  # file, default
    res = simulate(VehicleModel.from_file(), sc, SimOptions(backend="fast-vm"))
    assert res.stopped == "" and res.summary["controller"] == "yaw_p" and controller_name(res) == "P on the yaw rate"
    q, i = np.degrees(res.series("q")), int(round(0.1 / sc.dt))
    hand = [20.0 * (1.0 - math.exp(-25.0 * t)) for t in (0.1, 0.2)]
    assert abs(q[i] - hand[0]) < 0.2 and abs(q[-1] - hand[1]) < 0.05
    (tmp_path / "bad.toml").write_text(table.replace("K_p", "K_q"))
    with pytest.raises(SchemaError, match=r"\[yaw_p\] K_q: unknown key"):
        load_scenario(tmp_path / "bad.toml")
    capsys.readouterr()
    assert main(["simulate", "--help"]) == 0
    assert "yaw_p" in capsys.readouterr().out


def test_figure_example_draws_the_runs_yaw_rate():
    from supercav_casadi.plotting.render import DEG

    ns = run_example("figure")
    res, line, png = ns["res"], ns["q_line"], ns["png"]
    np.testing.assert_allclose(line.get_ydata(), res.series("q") * DEG, rtol=0, atol=0)
    np.testing.assert_allclose(line.get_xdata(), res.t)
    assert png.name == "yaw_tracking.png" and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 5_000
    plt.close("all")


@pytest.fixture
def turn_rates_study(tmp_path, monkeypatch):
    """The worked study's two modules written where the package finds them (``studies/``,
    ``plotting/``, here on an extra search path) and its entry in the registry."""
    import sys

    import supercav_casadi.plotting as plotting_pkg
    import supercav_casadi.studies as studies_pkg
    from supercav_casadi.studies import registry

    code = examples(GUIDE.read_text(encoding="utf-8"))
    for room, pkg, block in (("studies", studies_pkg, "study-module"), ("plotting", plotting_pkg, "study-figures")):
        (tmp_path / room).mkdir()
        (tmp_path / room / "turn_rates.py").write_text(code[block])
        monkeypatch.setattr(pkg, "__path__", [*pkg.__path__, str(tmp_path / room)])
    entry = run_example("study-registry")["TURN_RATES"]
    monkeypatch.setitem(registry.STUDIES, "turn-rates", entry)
    yield entry
    for m in ("supercav_casadi.studies.turn_rates", "supercav_casadi.plotting.turn_rates"):
        sys.modules.pop(m, None)


def test_the_worked_study_is_a_command_a_store_a_figure_and_a_report(turn_rates_study, tmp_path, capsys):
    """Three files and no other edit: ``supercav turn-rates`` is offered and runs a 0.2 s turn into a
    resumable store with its figure; ``supercav report`` shows it in the study's words; a second call
    finds the row and runs nothing. (One yaw rate: each builds its own closed loop; about 10 s of
    CPU, the build and the turn.)"""
    from supercav_casadi.cli import main
    from supercav_casadi.studies.summary import study_summary

    out = tmp_path / "tr"
    assert main(["turn-rates", "--help"]) == 0
    assert "--yaw-rates" in capsys.readouterr().out
    assert main(["turn-rates", "--out", str(out), "--yaw-rates", "15"]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert len(printed) == 1 and printed[0].startswith("  15.0 deg/s ->")
    assert (out / "turn_rates.png").stat().st_size > 1000
    d = study_summary(out)
    assert d["study"] == "turn-rates" and d["rows"] == 1
    (row,) = d["summary"]["rows"]
    # 0.2 s from straight flight: the spin-up has reached the command and overshoots it (17.04 deg/s at
    # 15 when the guide was written); a turn to port, nowhere near the steady limit (~34 deg/s)
    assert row["yaw_rate_deg_s"] == 15.0 and 15.0 < row["final_yaw_rate_deg_s"] < 20.0
    assert main(["report", str(out)]) == 0
    assert printed[0] in capsys.readouterr().out
    assert main(["turn-rates", "--out", str(out), "--yaw-rates", "15"]) == 0  # resumed: nothing to run
    assert d["summary"]["runs_this_call"] == 1 and study_summary(out)["summary"]["runs_this_call"] == 0
    # the entry's columns and redraw: read back as data with units, its figure drawn from the folder
    from supercav_casadi.studies.reader import read_study

    data = read_study(out)
    assert [r["yaw_rate_deg_s"] for r in data.rows.values()] == [15.0]
    assert data.units()["final_yaw_rate_deg_s"] == "deg/s"
    assert main(["plot", str(out), "--out", str(tmp_path / "again")]) == 0
    assert (tmp_path / "again" / "turn_rates.png").stat().st_size > 1000
