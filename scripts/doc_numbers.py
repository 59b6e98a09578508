#!/usr/bin/env python3
"""Compute every size and count the docs quote about the compiled code; write docs/numbers.json.

    python scripts/doc_numbers.py [--work DIR] [--out docs/numbers.json]

Builds what a user builds with the CLI's defaults and reads the numbers from the build:

* ``supercav codegen --target cortex-m7`` (200 cases) and ``--controller --target cortex-m7``
  (2,000 steps of the 20 deg/s circle, the default controller), and the theta variant of
  the allocator (free m0, sigma, C_x0) for the M7: object and ELF sizes
  (``arm-none-eabi-size``), the stub's test-case arrays and workspace in the ELF
  (``arm-none-eabi-nm -S``), the worst stack path (``-fcallgraph-info=su``);
* the controller's state ``z`` for every controller and both guidance laws;
* the absurd set of ``test_alloc`` (its statuses), on the host;
* the host's sin/cos builds against armhf's (:mod:`supercav_casadi.codegen.libm`).

Each entry of ``values`` has the number, its text as the docs write it and the doc that
quotes it; ``tests/test_doc_numbers.py`` checks that every such text is in its doc and
that a fresh build gives the recorded numbers. Needs gcc, arm-none-eabi-gcc (newlib) and,
for the libm entry, arm-linux-gnueabihf-gcc and qemu-arm.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "docs" / "numbers.json"
ALLOC_DOC, CONTROL_DOC = "docs/allocation.md", "docs/control.md"


def _version(tool: str) -> str | None:
    if shutil.which(tool) is None:
        return None
    return subprocess.run([tool, "--version"], capture_output=True, text=True).stdout.splitlines()[0]


def machine() -> dict:
    """The machine and the compilers the numbers come from."""
    cpu = "unknown"
    try:
        for ln in Path("/proc/cpuinfo").read_text().splitlines():
            if ln.startswith("model name"):
                cpu = ln.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "system": platform.platform(), "gcc": _version("gcc"),
            "arm-none-eabi-gcc": _version("arm-none-eabi-gcc"),
            "arm-linux-gnueabihf-gcc": _version("arm-linux-gnueabihf-gcc"), "libc": " ".join(platform.libc_ver())}


class Values:
    """The ``values`` table: number, the text the doc writes, the doc."""

    def __init__(self):
        self.table = {}

    def add(self, key: str, value, doc: str, text: str | None = None, what: str = ""):
        if text is None:
            text = f"{value:,}" if isinstance(value, int) else str(value)
        self.table[key] = {"value": value, "text": text, "doc": doc, "what": what}


def _make(folder: Path, *targets: str) -> str:
    r = subprocess.run(["make", "-s", *targets], cwd=folder, capture_output=True, text=True)
    if r.returncode:
        raise SystemExit(f"doc_numbers: make {' '.join(targets)} failed in {folder}:\n{r.stdout}\n{r.stderr}")
    return r.stdout


def m7_allocator(model, work: Path, v: Values, p_free: bool = False) -> None:
    from supercav_casadi.codegen.allocator import generate_allocator
    from supercav_casadi.codegen.sizes import CallGraph, case_array_bytes, section_sizes, symbol_sizes

    tag = "m7_theta" if p_free else "m7_alloc"
    kw = {"n_cases": 20, "cl_stride": None} if p_free else {}  # the p_free folder: sizes of code only
    out = generate_allocator(model, work / tag, target="cortex-m7", **kw)
    _make(out, "all")
    s = section_sizes(out, ["m7_alloc.o", "m7_gen.o", "m7_alloc.elf"])
    sym = symbol_sizes(out / "m7_alloc.elf")
    stack = CallGraph(out).worst("supercav_alloc_solve_opt")
    v.add(f"{tag}_solver_text", s["m7_alloc.o"]["text"], ALLOC_DOC, what="supercav_alloc.o .text on the M7 [B]")
    v.add(f"{tag}_model_text", s["m7_gen.o"]["text"], ALLOC_DOC, what="supercav_alloc_gen.o .text [B]")
    v.add(f"{tag}_workspace", sym["ws"], ALLOC_DOC, what="sizeof(supercav_alloc_workspace) on the M7 [B]")
    v.add(f"{tag}_stack", stack.bytes, ALLOC_DOC,
          what="worst static stack path from supercav_alloc_solve_opt [B]: " +
          " -> ".join(f"{n} {b}" for n, b in stack.chain))
    if p_free:
        return
    cases = case_array_bytes(sym)
    v.add("m7_alloc_elf_text", s["m7_alloc.elf"]["text"], ALLOC_DOC, what="m7_alloc.elf .text (200 cases) [B]")
    v.add("m7_alloc_elf_data", s["m7_alloc.elf"]["data"], ALLOC_DOC, what="m7_alloc.elf .data [B]")
    v.add("m7_alloc_elf_bss", s["m7_alloc.elf"]["bss"], ALLOC_DOC, what="m7_alloc.elf .bss [B]")
    v.add("m7_alloc_elf_cases", cases, ALLOC_DOC, what="of the ELF's .text: the stub's case arrays [B]")
    v.add("m7_alloc_elf_program", s["m7_alloc.elf"]["text"] - cases, ALLOC_DOC,
          what="the ELF's .text without the case arrays [B]")


def m7_controller(model, work: Path, v: Values) -> None:
    from supercav_casadi.codegen.controller import generate_controller
    from supercav_casadi.codegen.sizes import CallGraph, case_array_bytes, section_sizes, symbol_sizes
    from supercav_casadi.simulation.scenario import load_scenario
    from supercav_casadi.studies.presets import PATH_CONTROLLER

    sc = load_scenario(yaw_rate=math.radians(20.0), controller=PATH_CONTROLLER)  # the CLI's defaults
    out = generate_controller(model, sc, work / "m7_ctrl", steps=2000, target="cortex-m7")
    _make(out, "all")
    objs = ["m7_controller.o", "m7_ctrl_gen.o", "m7_alloc.o", "m7_gen.o", "m7_alloc_casadi.o"]
    s = section_sizes(out, objs + ["m7_ctrl.elf"])
    sym = symbol_sizes(out / "m7_ctrl.elf")
    g = CallGraph(out)
    stack = g.worst("supercav_controller_step")
    alloc_ws = g.frames.get("supercav_alloc_casadi.c:ext_solve")
    cases = case_array_bytes(sym)
    v.add("m7_ctrl_code_text", sum(s[o]["text"] for o in objs), ALLOC_DOC,
          what="the controller's five objects, .text together [B]")
    v.add("m7_ctrl_gen_text", s["m7_ctrl_gen.o"]["text"], ALLOC_DOC, what="supercav_ctrl_gen.o .text [B]")
    v.add("m7_ctrl_elf_text", s["m7_ctrl.elf"]["text"], ALLOC_DOC, what="m7_ctrl.elf .text (2,000 steps) [B]")
    v.add("m7_ctrl_elf_cases", cases, ALLOC_DOC, what="of it: the stub's recorded states [B]")
    v.add("m7_ctrl_workspace", sym["ws"], ALLOC_DOC, what="sizeof(supercav_controller_workspace) on the M7 [B]")
    v.add("m7_ctrl_stack", stack.bytes, ALLOC_DOC,
          what="worst static stack path from supercav_controller_step [B]: " +
          " -> ".join(f"{n} {b}" for n, b in stack.chain))
    v.add("m7_ctrl_stack_alloc_ws", alloc_ws, ALLOC_DOC,
          what="of it: ext_solve's frame, the allocator's workspace as a local [B]")
    v.add("m7_ctrl_stack_external", ", ".join(stack.external), ALLOC_DOC, text=None,
          what="callees outside the graph (newlib, libgcc), counted 0")
    host = json.loads(_make(out, "host-test").strip().splitlines()[-1])  # the replay on the host
    v.add("host_ctrl_workspace", host["workspace_bytes"], CONTROL_DOC,
          what="sizeof(supercav_controller_workspace) on x86-64 [B]")


def controller_states(model, v: Values) -> None:
    from supercav_casadi.codegen.controller import controller_layout
    from supercav_casadi.simulation.closed_loop import ClosedLoop
    from supercav_casadi.simulation.scenario import load_scenario
    from supercav_casadi.studies.presets import CONTROLLERS, montecarlo_scenario

    for kind in CONTROLLERS:
        for guidance in ("yaw_rate", "los"):
            sc = load_scenario(yaw_rate=0.3, controller=kind)
            if guidance == "los":
                sc = montecarlo_scenario(sc, model.params.V, controller=kind)
            cl = ClosedLoop(model, sc)
            Z = controller_layout(cl)
            key = f"z_{kind}_{guidance}"
            v.add(key, Z.size, CONTROL_DOC, what=f"controller state z [numbers], {kind}, {guidance} guidance")
            v.add(f"{key}_adaptive", Z.block_size("controller"), CONTROL_DOC, what="of it: the adaptive state")
    v.add("z_records", cl.delay.K + 1, CONTROL_DOC, what="cavity records in z's delay buffer (K+1)")
    v.add("z_record_size", Z.block_size("buffer") // (cl.delay.K + 1), CONTROL_DOC, what="numbers per record")


def absurd_set(work: Path, v: Values) -> None:
    folder = work / "m7_alloc"  # its Makefile.host builds the host test program from the same sources
    subprocess.run(["make", "-s", "-f", "Makefile.host", "test_alloc"], cwd=folder, check=True, capture_output=True)
    rep = json.loads(subprocess.run(["./test_alloc", "1"], cwd=folder, capture_output=True,
                                    text=True).stdout.strip().splitlines()[-1])
    st = rep["absurd_statuses"]
    v.add("absurd_n", rep["absurd"]["n"], ALLOC_DOC, what="absurd inputs of test_alloc")
    for name in ("converged", "not_converged", "clipped", "invalid_input"):
        v.add(f"absurd_{name}", st[name], ALLOC_DOC, what=f"of them {name}")


def host_workspaces(work: Path, v: Values) -> None:
    """sizeof(supercav_alloc_workspace) on the host, nominal and theta variant (the libraries
    GeneratedAllocator builds from the M7 folders' sources through their Makefile.host)."""
    from supercav_casadi.allocation.c_solver import GeneratedAllocator

    v.add("host_alloc_workspace", GeneratedAllocator(work / "m7_alloc").workspace_bytes, ALLOC_DOC,
          what="sizeof(supercav_alloc_workspace) on x86-64 [B]")
    v.add("host_theta_workspace", GeneratedAllocator(work / "m7_theta").workspace_bytes, ALLOC_DOC,
          what="the same, theta variant (three entries) [B]")


def qemu_default_libm(work: Path, v: Values) -> None:
    """``make qemu-default-libm`` in the two M7 folders (their Makefile.host): how far the
    host's default sin/cos build moves the results from armhf's (``make qemu``: none)."""
    for tag, folder, unit in (("alloc", "m7_alloc", "results"), ("ctrl", "m7_ctrl", "steps")):
        for target in ("qemu", "qemu-default-libm"):
            out = subprocess.run(["make", "-s", "-f", "Makefile.host", target], cwd=work / folder,
                                 capture_output=True, text=True)
            rep = json.loads(out.stdout.strip().splitlines()[-1])
            name = "portable" if target == "qemu" else "default"
            v.add(f"qemu_{tag}_{name}_differ", rep["bit_differences"], ALLOC_DOC,
                  what=f"{unit} of {rep['compared']} that differ in any bit, host libm {name}")
            if name == "default":
                v.add(f"qemu_{tag}_compared", rep["compared"], ALLOC_DOC, what=f"{unit} compared")
                v.add(f"qemu_{tag}_default_max", rep["max_delta_diff_rad"], ALLOC_DOC,
                      text=f"{rep['max_delta_diff_rad']:.1e}", what="largest deflection difference [rad]")


def libm(work: Path, v: Values) -> None:
    from supercav_casadi.codegen.libm import libm_differences

    rep = libm_differences(work / "libm", 200000)
    v.add("libm_n", rep["n"], ALLOC_DOC, what="probe arguments in [-4, 4]")
    v.add("libm_sin_fma", rep["host_default_vs_portable"]["sin"], ALLOC_DOC,
          what="of them: sin of the host's default (FMA) build differs from the portable build")
    v.add("libm_cos_fma", rep["host_default_vs_portable"]["cos"], ALLOC_DOC, what="the same for cos")
    if rep["arm_vs_host_portable"] is not None:
        v.add("libm_arm_vs_portable", rep["arm_vs_host_portable"]["sin"] + rep["arm_vs_host_portable"]["cos"],
              ALLOC_DOC, what="armhf's sin and cos against the host's portable build: differing results")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default=None, help="build folder (default: a temporary one, removed)")
    ap.add_argument("--out", default=str(OUT), help="the JSON written (default: docs/numbers.json)")
    args = ap.parse_args(argv)
    for tool in ("gcc", "make", "arm-none-eabi-gcc"):
        if shutil.which(tool) is None:
            print(f"doc_numbers: {tool} is not on PATH (the M7 numbers come from a build)", file=sys.stderr)
            return 2
    from supercav_casadi.model import VehicleModel

    model = VehicleModel.from_file(None)
    v = Values()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.work) if args.work else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        controller_states(model, v)
        m7_allocator(model, work, v)
        m7_allocator(VehicleModel.from_file(None, free=("m0", "sigma", "C_x0")), work, v, p_free=True)
        m7_controller(model, work, v)
        absurd_set(work, v)
        host_workspaces(work, v)
        libm(work, v)
        if shutil.which("qemu-arm") and shutil.which("arm-linux-gnueabihf-gcc"):
            qemu_default_libm(work, v)
    doc = {"note": "Produced by scripts/doc_numbers.py from the package's default vehicle and scenario; "
                   "each value's text is what its doc writes (tests/test_doc_numbers.py checks both).",
           "date_utc": time.strftime("%Y-%m-%d", time.gmtime()), "machine": machine(), "values": v.table}
    Path(args.out).write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {args.out}: {len(v.table)} values")
    return 0


if __name__ == "__main__":
    sys.exit(main())
