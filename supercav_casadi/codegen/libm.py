"""Why the host and 32-bit ARM Linux differ at all: glibc's sin and cos.

The generated C calls three functions of libm: ``sqrt`` (correctly rounded everywhere)
and ``sin`` and ``cos`` (not correctly rounded: within 1 ulp). glibc on x86-64 carries
several builds of ``sin`` and ``cos`` and picks one when a program loads: on a CPU with
FMA and AVX2 the one compiled with ``-mfma`` (``__sin_fma``), whose fused multiply-adds
round some arguments differently from the portable build; armhf's glibc runs the
portable C. One ulp in one force at one step is enough to make a replay differ in its
last bits from then on (and by more where saturation turns a tie one way).

:data:`HOST_PORTABLE_LIBM` is the environment setting that makes the host's glibc pick
the portable build (the generated Makefiles' ``HOST_LIBM``, the same text); with it the
host and qemu-arm give the same bits (``make qemu`` in a generated folder).
:func:`libm_differences` counts the arguments on which the builds differ.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

__all__ = ["HOST_PORTABLE_LIBM", "libm_differences"]

TEMPLATES = Path(__file__).resolve().parent / "templates"
# glibc >= 2.33 spells the features AVX2, FMA, FMA4; older ones *_Usable; unknown names are ignored
HOST_PORTABLE_LIBM = ("GLIBC_TUNABLES", "glibc.cpu.hwcaps=-AVX2,-FMA,-FMA4,-AVX2_Usable,-FMA_Usable,-FMA4_Usable")


def _count(a: list, b: list) -> dict:
    """Arguments whose sin (cos) lines differ between two probe outputs."""
    sin = sum(1 for x, y in zip(a, b) if x.split()[1] != y.split()[1])
    cos = sum(1 for x, y in zip(a, b) if x.split()[2] != y.split()[2])
    return {"sin": sin, "cos": cos}


def libm_differences(work: str | Path, n: int = 200000, cc: str = "gcc", armcc: str = "arm-linux-gnueabihf-gcc",
                     qemu: str = "qemu-arm") -> dict:
    """sin and cos of ``n`` seeded arguments in [-4, 4]: the host's default libm against
    its portable build, and armhf's glibc (static, under qemu-arm) against both.

    Returns ``{"n": n, "host_default_vs_portable": {"sin": .., "cos": ..},
    "arm_vs_host_portable": {..}, "arm_vs_host_default": {..}}`` (counts of arguments).
    Needs ``cc``; the ARM entries are None when ``armcc`` or ``qemu`` is missing.
    """
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    src = work / "libm_probe.c"
    shutil.copy(TEMPLATES / "libm_probe.c", src)
    flags = ["-std=c99", "-O2", "-ffp-contract=off", "-fno-fast-math"]
    subprocess.run([cc, *flags, str(src), "-o", str(work / "probe_host"), "-lm"], check=True)
    key, value = HOST_PORTABLE_LIBM

    def run(cmd, env=None):
        return subprocess.run([*cmd, str(n)], capture_output=True, text=True, check=True,
                              env=None if env is None else os.environ | env).stdout.splitlines()

    default = run([str(work / "probe_host")])
    portable = run([str(work / "probe_host")], {key: value})
    out = {"n": n, "host_default_vs_portable": _count(default, portable), "arm_vs_host_portable": None,
           "arm_vs_host_default": None}
    if shutil.which(armcc) and shutil.which(qemu):
        subprocess.run([armcc, *flags, "-static", str(src), "-o", str(work / "probe_arm"), "-lm"], check=True)
        arm = run([qemu, str(work / "probe_arm")])
        out["arm_vs_host_portable"] = _count(arm, portable)
        out["arm_vs_host_default"] = _count(arm, default)
    return out
