"""The C on 32-bit ARM Linux (qemu-arm) against the host, bit for bit, and why it needs
the host's portable sin and cos.

* the cause: glibc on x86-64 runs an FMA build of ``sin`` and ``cos`` on a CPU with FMA
  and AVX2; on 10^5 seeded arguments in [-4, 4] it differs from the portable build in the
  last bit for some (measured on the 2-core Intel Xeon VM: 154 sin, 128 cos of 2*10^5),
  and armhf's glibc equals the portable build on every one;
* the generated Makefiles run the host on that portable build (``HOST_LIBM``, the text
  of :data:`~supercav_casadi.codegen.libm.HOST_PORTABLE_LIBM`), both sides built with
  ``-ffp-contract=off``: the theta variant of the allocator gives the host's results bit
  for bit (the nominal allocator: tests/test_alloc_embedded.py; the controller:
  tests/test_controller_replay.py).

Skipped with a message when arm-linux-gnueabihf-gcc or qemu-arm is missing (.ci/run
installs them).
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from supercav_casadi.codegen.allocator import TEMPLATES, build_allocator, generate_allocator
from supercav_casadi.codegen.libm import HOST_PORTABLE_LIBM, libm_differences
from supercav_casadi.model import VehicleModel

pytestmark = [
    pytest.mark.skipif(shutil.which("gcc") is None, reason="no gcc on PATH"),
    pytest.mark.skipif(shutil.which("arm-linux-gnueabihf-gcc") is None or shutil.which("qemu-arm") is None,
                       reason="arm-linux-gnueabihf-gcc or qemu-arm missing (apt-get install gcc-arm-linux-gnueabihf "
                              "libc6-dev-armhf-cross qemu-user): ARM Linux comparison not run"),
]


def _cpu_flags() -> set:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return set()
    return {f for ln in text.splitlines() if ln.startswith("flags") for f in ln.split(":", 1)[1].split()}


def test_libm_is_the_cause(tmp_path):
    """armhf's sin and cos equal the host's portable build on every argument; the host's
    default build differs on some where the CPU has FMA (that is the build it picks)."""
    rep = libm_differences(tmp_path, 100000)
    assert rep["arm_vs_host_portable"] == {"sin": 0, "cos": 0}
    flags = _cpu_flags()
    if {"fma", "avx2"} <= flags:
        assert rep["host_default_vs_portable"]["sin"] > 0 and rep["host_default_vs_portable"]["cos"] > 0, rep
        assert rep["arm_vs_host_default"] == rep["host_default_vs_portable"]
    else:
        assert rep["host_default_vs_portable"] == {"sin": 0, "cos": 0}, (rep, "no FMA: one build")


@pytest.mark.parametrize("makefile", ["Makefile.host", "Makefile.controller"])
def test_makefiles_run_the_host_on_the_portable_libm(makefile):
    text = (TEMPLATES / makefile).read_text()
    assert f"HOST_LIBM = {HOST_PORTABLE_LIBM[0]}={HOST_PORTABLE_LIBM[1]}\n" in text
    assert "FP = -ffp-contract=off -fno-fast-math\n" in text
    assert "$(HOST_LIBM) ./" in text


def test_theta_variant_on_qemu_is_the_host_bit_for_bit(tmp_path):
    """The theta variant (free m0, sigma, C_x0; nominal theta through the nominal entry
    points): 20 reachable cases and their 80 saturated variants."""
    pmodel = VehicleModel.from_file(None, free=("m0", "sigma", "C_x0"))
    out = generate_allocator(pmodel, tmp_path / "p_free", n_cases=20, cl_stride=None)
    build_allocator(out)
    assert "supercav_alloc_solve_theta" in (out / "supercav_alloc.h").read_text()
    r = subprocess.run(["make", "-s", "qemu"], cwd=out, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads(r.stdout.strip().splitlines()[-1])
    assert rep["compared"] == 100 and rep["bit_differences"] == 0 and rep["max_delta_diff_rad"] == 0.0
