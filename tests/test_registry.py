"""The studies' registry, their run options and the floors of the package.

``studies.registry.STUDIES`` is what ``supercav report`` reads instead of testing a study's
name; ``studies.options.RunOptions`` is how every study runs; the package's imports only go
down the floors (params -> physics -> model -> allocation -> control/guidance -> simulation ->
studies -> cli), imports inside functions included. None of these tests runs a simulation.
"""

from __future__ import annotations

import ast
import importlib
import math
from pathlib import Path

import pytest

from supercav_casadi.studies import montecarlo as mc_study, registry, robustness as rb, sweep as sweep_study
from supercav_casadi.studies.options import RunOptions
from supercav_casadi.studies.series import MAX_SERIES

PACKAGE = Path(__file__).resolve().parents[1] / "supercav_casadi"


# ------------------------------------------------------------------ RunOptions
def test_run_options_defaults_run_in_this_process_and_keep_the_studys_own_series_policy():
    o = RunOptions()
    assert (o.out, o.fresh, o.workers, o.scheduler, o.build_dir, o.progress) == (None, False, 1, None, None, None)
    assert (o.keep, o.max_series, o.figures) == (None, MAX_SERIES, True)
    assert o.keep_or("all") == "all" and RunOptions(keep="first").keep_or("all") == "first"


def test_run_options_out_becomes_a_path_and_with_changes_one_field():
    o = RunOptions("some/where", workers=2)
    assert isinstance(o.out, Path) and o.out == Path("some/where")
    sub = o.with_(out=o.out / "sweep", keep=None)
    assert sub.out == Path("some/where/sweep") and sub.workers == 2 and o.out == Path("some/where")


@pytest.mark.parametrize("kw, named", [
    (dict(workers=0), "workers"), (dict(workers=True), "workers"), (dict(workers=1.5), "workers"),
    (dict(max_series=-1), "max_series"), (dict(max_series=2.0), "max_series"),
    (dict(keep="some"), "--keep-series 'some'"),
])
def test_run_options_refuse_a_bad_option_in_one_line_naming_it(kw, named):
    with pytest.raises(ValueError) as exc:
        RunOptions(**kw)
    assert named in str(exc.value) and "\n" not in str(exc.value)


def test_run_options_refuse_an_unknown_option_and_a_study_without_a_folder():
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['worker'\]"):
        RunOptions().with_(worker=2)
    with pytest.raises(ValueError, match="montecarlo: RunOptions.out is None"):
        RunOptions().folder("montecarlo")


def test_workers_none_means_every_cpu_and_is_allowed():
    assert RunOptions(workers=None).workers is None


# ------------------------------------------------------------------ the registry
def test_every_study_a_manifest_names_has_an_entry_and_its_figures_exist():
    """The names the studies write into their manifests (and reproduce's folder), each with its
    figures importable by name: a renamed plotting function fails here, not in a user's study."""
    assert set(registry.STUDIES) == {"circle", "disturbed-circle", "sweep", "montecarlo", "robustness",
                                     "envelope", "reproduce", "tune", "tune-validation", "tune-actuator"}
    for name, e in registry.STUDIES.items():
        assert e.name == name
        for ref in (e._summary, e._text):  # the report's functions importable by name too
            assert ref is None or callable(registry.resolve(ref)), ref
        for spec in e.figures:
            module, _, fn = spec.partition(":")
            assert callable(getattr(importlib.import_module(module), fn)), spec


def test_the_failed_predicates_are_the_studies_own():
    """A row that planed for 1 % of the time failed in the Monte Carlo and the sweep; a sweep case
    with an error failed; a robustness run that did not pass and ran failed, a refused one did
    not (it has no series to keep)."""
    e = registry.STUDIES
    assert e["montecarlo"].failed is mc_study.montecarlo_failed
    assert e["sweep"].failed is sweep_study.sweep_failed
    assert e["robustness"].failed is rb.robustness_failed
    planed = {"stopped": "", "allocation_failures": 0, "saturated_steps": 0, "planing_time_fraction": 0.01}
    clean = planed | {"planing_time_fraction": 0.0}
    assert e["montecarlo"].failed(planed) and not e["montecarlo"].failed(clean)
    assert e["sweep"].failed({"error": "no space left"}) and not e["sweep"].failed(clean)
    assert e["robustness"].failed({"passed": False, "error": ""})
    assert not e["robustness"].failed({"passed": False, "error": "refused sample"})
    assert not e["robustness"].failed({"passed": True, "error": ""})


def _report(study, summary):
    return {"study": study, "folder": "/f", "manifest_hash": "0123456789abcdef", "rows": 2, "series": 1,
            "summary": summary}


def test_report_text_is_the_entrys_and_falls_back_to_the_summarys_numbers():
    """An envelope's text lists its points; an envelope summary without rows, a study without a
    text of its own and a name not registered get the flattened numbers under the same head."""
    rows = [{"axis": "sigma", "value": 0.026, "max_yaw_rate_deg_s": 41.5, "status": "Solve_Succeeded"}]
    env = registry.report_text(_report("envelope", {"rows": rows}))
    assert env.splitlines()[0] == "/f: envelope study (manifest 0123456789ab), 2 rows, 1 kept series"
    assert "sigma" in env.splitlines()[1] and "41.50 deg/s" in env
    for study in ("envelope", "circle", "a-study-of-tomorrow"):
        text = registry.report_text(_report(study, {"max_cross_track_m": 0.5, "nested": {"x": 2}}))
        assert text.splitlines()[0].startswith(f"/f: {study} study")
        assert "max_cross_track_m" in text and "0.5" in text and "nested.x" in text
    assert registry.entry("a-study-of-tomorrow").summary is None


def test_the_montecarlo_summary_is_recomputed_from_the_rows():
    """Two rows of max cross-track 1 and 3 m: the mean is 2 m whatever summary.json says."""
    class St:
        rows = {0: {"run": 0, "max_cross_track_m": 1.0, "rmse_cross_track_m": 0.5, "max_abs_roll_rate_deg_s": 0.1,
                    "stopped": ""},
                1: {"run": 1, "max_cross_track_m": 3.0, "rmse_cross_track_m": 1.5, "max_abs_roll_rate_deg_s": 0.2,
                    "stopped": "stopped at t = 1 s: planing"}}
        series_ids = [0]
        manifest = {"config": {"study": "montecarlo"}}
    got = registry.STUDIES["montecarlo"].summary(Path("/f"), St(), {"runs_requested": 2, "mean_max_cross_track_m": 9.0})
    assert got["mean_max_cross_track_m"] == pytest.approx(2.0) and got["runs"] == 2 and got["complete"]
    assert got["stopped_runs"] == [1] and got["kept_series"] == [0]
    assert math.isclose(got["max_roll_rate_deg_s"], 0.2)


# ------------------------------------------------------------------ the floors
def _imports(path: Path):
    """Every ``supercav_casadi`` room a module imports, at the top or inside a function."""
    rel = path.relative_to(PACKAGE).with_suffix("").parts
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = list(rel[:-node.level]) if node.level <= len(rel) - 1 else []
            target = base + (node.module.split(".") if node.module else [n.name for n in node.names][:1])
            if target:
                yield target[0], node.lineno
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names = [node.module] if isinstance(node, ast.ImportFrom) else [a.name for a in node.names]
            for n in names:
                if n and n.startswith("supercav_casadi."):
                    yield n.split(".")[1], node.lineno


@pytest.mark.parametrize("room, above", [("allocation", ("studies", "cli")), ("codegen", ("studies", "cli")),
                                         ("simulation", ("studies", "cli")), ("studies", ("cli",))])
def test_no_import_goes_back_up_to_the_studies_or_the_cli(room, above):
    """``studies`` never imports the CLI; ``simulation``, ``allocation`` and ``codegen`` never import
    ``studies`` (``default_disturbed_yaw_rate`` lives in ``allocation.trim`` for the code generator),
    imports inside functions included."""
    up = [f"{f.relative_to(PACKAGE)}:{line} imports {target}" for f in sorted((PACKAGE / room).rglob("*.py"))
          for target, line in _imports(f) if target in above]
    assert not up, up

    # the check sees an import inside a function
    probe = [t for t, _ in _imports(PACKAGE / "cli" / "text.py")]
    assert "studies" in probe


def test_the_studies_rooms_are_at_most_450_lines():
    big = {f.name: n for f in (PACKAGE / "studies").glob("*.py")
           if (n := len(f.read_text().splitlines())) > 450}
    assert not big, big


# ------------------------------------------------------------------ the parser reads the registry
def test_the_study_commands_are_the_registrys_with_their_help_and_failed_policy():
    """Each entry with a command is a sub-command whose help is the entry's, and its
    ``--keep-series`` help says what the entry's ``failed`` counts."""
    from supercav_casadi.cli.parser import build_parser

    _, subs = build_parser()
    commands = {e.command: e for e in registry.study_commands()}
    assert set(commands) == {"envelope", "sweep", "montecarlo", "robustness", "reproduce", "tune"}
    for name, e in commands.items():
        assert subs[name].description == e.help
        keep = next((a for a in subs[name]._actions if a.dest == "keep_series"), None)
        if keep is not None:
            assert e.failed_means and e.failed_means in keep.help, name


def test_a_new_registry_entry_is_a_command_without_a_parser_edit(monkeypatch, capsys):
    """A study registered with its options and run functions: ``supercav toy --n 3`` parses and
    runs it, and its misspelt flag is refused like any other command's."""
    from supercav_casadi.cli import main

    seen = {}

    def options(p):
        p.add_argument("--n", type=int, default=1, help="how many")

    def run(args):
        seen["n"] = args.n
        return 0

    toy = registry.StudyEntry("toy", command="toy", help="a toy study", options=options, run=run)
    monkeypatch.setitem(registry.STUDIES, "toy", toy)
    assert main(["toy", "--n", "3"]) == 0 and seen == {"n": 3}
    assert main(["toy", "--m", "3"]) == 2
    assert "unrecognized arguments: --m" in capsys.readouterr().err


def test_a_registry_entry_naming_a_missing_function_is_refused_in_one_line():
    with pytest.raises(ValueError) as exc:
        registry.resolve("supercav_casadi.studies.sweep:no_such_function")
    assert "no_such_function" in str(exc.value) and "\n" not in str(exc.value)
    assert registry.resolve(None) is None and registry.resolve(len) is len


def test_the_parser_reads_the_registry_without_importing_the_studies():
    """The registry names its functions, so ``supercav --help`` imports no study module."""
    import subprocess
    import sys

    code = ("import sys; from supercav_casadi.cli.parser import build_parser; build_parser(); "
            "print(sorted(m for m in sys.modules if m.startswith('supercav_casadi.studies.')))")
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "montecarlo" not in loaded and "robustness" not in loaded and "sweep" not in loaded, loaded


@pytest.mark.parametrize("argv", [["--help"], ["robustness", "--no-such-flag"], ["tune", "--help"],
                                  ["export", "--help"]])
def test_the_command_line_starts_without_casadi_numpy_or_matplotlib(argv):
    """``supercav --help``, a command's help and a refused flag import none of CasADi, NumPy or
    matplotlib (each a second or so of start-up): the commands import them when they run."""
    import json
    import subprocess
    import sys

    code = ("import json, sys\nfrom supercav_casadi.cli import main\n"
            f"try:\n    main({argv!r})\nexcept SystemExit:\n    pass\n"
            "print(json.dumps([m for m in ('casadi', 'numpy', 'matplotlib') if m in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert json.loads(out.strip().splitlines()[-1]) == [], (argv, out[-300:])
