"""Cortex-M7 builds of the generated controller and of the theta variant of the allocator.

``supercav codegen --controller --target cortex-m7 --build`` and the theta variant
(free m0, sigma, C_x0) built with arm-none-eabi-gcc (``-mcpu=cortex-m7 -mfpu=fpv5-d16
-mfloat-abi=hard``, newlib-nano): every object code and constants only (no .data, no
.bss), no malloc/free/stdio linked, every frame of a static size, no recursion (the call
graph from ``-fcallgraph-info=su`` has a deepest path). The sizes and the stack depth are
the build's, compared with the ones docs/numbers.json records (scripts/doc_numbers.py)
when the compiler is the one that wrote them. Skipped with a message without the
toolchain (.ci/run installs it).
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from supercav_casadi.cli import main as cli_main
from supercav_casadi.codegen.allocator import generate_allocator
from supercav_casadi.codegen.sizes import CallGraph, case_array_bytes, section_sizes, symbol_sizes
from supercav_casadi.model import VehicleModel

pytestmark = [
    pytest.mark.skipif(shutil.which("gcc") is None, reason="no gcc on PATH"),
    pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None,
                       reason="arm-none-eabi-gcc missing (apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi): "
                              "Cortex-M7 builds not run"),
]
NUMBERS = json.loads((Path(__file__).resolve().parent.parent / "docs" / "numbers.json").read_text())
FORBIDDEN = {"malloc", "free", "calloc", "realloc", "_malloc_r", "_free_r", "printf", "puts", "fwrite", "_write"}


def recorded(key):
    """The number docs/numbers.json records, or a skip when this compiler did not write it."""
    here = subprocess.run(["arm-none-eabi-gcc", "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    if here != NUMBERS["machine"]["arm-none-eabi-gcc"]:
        pytest.skip(f"docs/numbers.json was written with {NUMBERS['machine']['arm-none-eabi-gcc']!r}, this is "
                    f"{here!r}: run scripts/doc_numbers.py to compare")
    return NUMBERS["values"][key]["value"]


def make(folder, *targets):
    return subprocess.run(["make", "-s", *targets], cwd=folder, capture_output=True, text=True, timeout=900)


def _common(out: Path, elf: str, objs: list):
    r = make(out, "all")
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"no malloc, free or stdio in {elf}" in r.stdout
    s = section_sizes(out, objs + [elf])
    for o in objs:  # code and constants only
        assert s[o]["data"] == s[o]["bss"] == 0 and s[o]["text"] > 500, (o, s[o])
    nm = subprocess.run(["arm-none-eabi-nm", elf], cwd=out, capture_output=True, text=True).stdout
    names = {ln.split()[-1] for ln in nm.splitlines()}
    assert not names & FORBIDDEN
    su = "".join(p.read_text() for p in out.glob("*.su"))
    assert su and "dynamic" not in su  # every frame of a fixed size
    return s, symbol_sizes(out / elf), CallGraph(out), names


@pytest.fixture(scope="module")
def ctrl_m7(tmp_path_factory):
    out = tmp_path_factory.mktemp("ctrl_m7")
    assert cli_main(["codegen", "--controller", "--target", "cortex-m7", "--out", str(out), "--steps", "50",
                     "--build"]) == 0
    return out


CTRL_OBJS = ["m7_controller.o", "m7_ctrl_gen.o", "m7_alloc.o", "m7_gen.o", "m7_alloc_casadi.o"]


def test_controller_builds_for_the_m7(ctrl_m7):
    assert json.loads((ctrl_m7 / "manifest.json").read_text())["target"] == "cortex-m7"
    mk = (ctrl_m7 / "Makefile").read_text()
    assert "-mcpu=cortex-m7 -mfpu=fpv5-d16 -mfloat-abi=hard" in mk and "-ffp-contract=off" in mk
    s, sym, g, names = _common(ctrl_m7, "m7_ctrl.elf", CTRL_OBJS)
    assert {"supercav_controller_step", "supercav_alloc_solve_opt"} <= names
    stack = g.worst("supercav_controller_step")
    chain = [n for n, _ in stack.chain]
    # the deepest path runs through the allocator, its workspace a local of ext_solve
    assert "ext_solve" in chain and "supercav_alloc_solve_opt" in chain
    assert g.frames["supercav_alloc_casadi.c:ext_solve"] >= symbol_sizes(ctrl_m7 / "m7_ctrl.elf")["ws"] // 2
    assert {"sin", "cos"} <= set(stack.external)
    assert case_array_bytes(sym) == 50 * 12 * 8  # the 50 recorded states the stub reads


def test_controller_m7_numbers_are_the_recorded_ones(ctrl_m7):
    s, sym, g = section_sizes(ctrl_m7, CTRL_OBJS), symbol_sizes(ctrl_m7 / "m7_ctrl.elf"), CallGraph(ctrl_m7)
    assert sum(s[o]["text"] for o in CTRL_OBJS) == recorded("m7_ctrl_code_text")
    assert s["m7_ctrl_gen.o"]["text"] == recorded("m7_ctrl_gen_text")
    assert sym["ws"] == recorded("m7_ctrl_workspace")
    assert g.worst("supercav_controller_step").bytes == recorded("m7_ctrl_stack")
    assert g.frames["supercav_alloc_casadi.c:ext_solve"] == recorded("m7_ctrl_stack_alloc_ws")
    # the ELF of 2,000 steps (the docs' number) is this one's plus 1,950 more recorded states
    elf = section_sizes(ctrl_m7, ["m7_ctrl.elf"])["m7_ctrl.elf"]["text"]
    assert elf - case_array_bytes(sym) == recorded("m7_ctrl_elf_text") - recorded("m7_ctrl_elf_cases")


def test_the_controller_m7_build_needs_its_compiler(tmp_path, monkeypatch, capsys):
    """--target cortex-m7 --build without arm-none-eabi-gcc: one line, nothing generated."""
    real = shutil.which
    monkeypatch.setattr(shutil, "which", lambda name, *a, **k: None if name == "arm-none-eabi-gcc" else real(name))
    out = tmp_path / "m7"
    assert cli_main(["codegen", "--controller", "--target", "cortex-m7", "--out", str(out), "--steps", "5",
                     "--build"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "arm-none-eabi-gcc" in err[0]
    assert not (out / "Makefile").exists()


@pytest.fixture(scope="module")
def theta_m7(tmp_path_factory):
    pmodel = VehicleModel.from_file(None, free=("m0", "sigma", "C_x0"))
    return generate_allocator(pmodel, tmp_path_factory.mktemp("theta_m7"), n_cases=2, cl_stride=None,
                              target="cortex-m7")


def test_theta_variant_builds_for_the_m7(theta_m7):
    s, sym, g, names = _common(theta_m7, "m7_alloc.elf", ["m7_alloc.o", "m7_gen.o"])
    # one C entry point: the stub calls a thin wrapper of solve_full; the p_free entry is compiled
    # (its frame is in the call graph) and linked only when called
    assert "supercav_alloc_solve_full" in names and "supercav_alloc_solve_theta" in g.frames
    assert g.worst("supercav_alloc_solve_opt").bytes > 1000
    assert s["m7_alloc.o"]["text"] == recorded("m7_theta_solver_text")
    assert s["m7_gen.o"]["text"] == recorded("m7_theta_model_text")
    assert sym["ws"] == recorded("m7_theta_workspace")
    assert g.worst("supercav_alloc_solve_opt").bytes == recorded("m7_theta_stack")


def test_allocator_m7_numbers_are_the_recorded_ones(model, tmp_path):
    out = generate_allocator(model, tmp_path / "m7", n_cases=2, cl_stride=None, target="cortex-m7")
    s, sym, g, _ = _common(out, "m7_alloc.elf", ["m7_alloc.o", "m7_gen.o"])
    assert s["m7_alloc.o"]["text"] == recorded("m7_alloc_solver_text")
    assert s["m7_gen.o"]["text"] == recorded("m7_alloc_model_text")
    assert sym["ws"] == recorded("m7_alloc_workspace")
    assert g.worst("supercav_alloc_solve_opt").bytes == recorded("m7_alloc_stack")
    elf = s["m7_alloc.elf"]["text"]
    assert elf - case_array_bytes(sym) == recorded("m7_alloc_elf_program")
