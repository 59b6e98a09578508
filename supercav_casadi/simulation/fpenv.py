"""The floating-point environment a run is computed in, set to the default at its start.

A run's numbers are bit for bit the same on every repetition only if every
floating-point operation rounds the same way. The operations themselves are
fixed (the same compiled library, the same numpy and libm), but the modes of
the CPU's floating-point unit are per thread and inherited across ``fork``:
the rounding direction, and on x86-64 the MXCSR bits flush-to-zero (FTZ,
bit 15) and denormals-are-zero (DAZ, bit 6) that a shared library built with
``-ffast-math`` sets when it is loaded (gcc links ``crtfastmath.o`` into it).
With FTZ/DAZ on, a value below 2.2e-308 (an RBF basis function far from its
centre, a decayed adaptive weight) becomes 0, and a run differs from the same
run in a process that never loaded that library.

None of the libraries this package loads sets these modes (measured: no
``set_fast_math`` and no MXCSR write at load in any ``.so`` of numpy,
CasADi, matplotlib or Dask, nor in the compiled loops), but a user's plug-in,
a debugger or another package in the same process may. :func:`reset` puts the
C99 default environment back (``fesetenv(FE_DFL_ENV)``: round to nearest,
exceptions masked, FTZ/DAZ off), so that each run starts in the same modes
whatever ran before it in the process or its parent; ``simulate`` and
:meth:`~.runner.FastRunner.run` call it. :func:`state` reads the modes.

Only glibc has ``FE_DFL_ENV`` as the pointer ``-1``; elsewhere (macOS, musl,
Windows) both functions do nothing and return None.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import platform

__all__ = ["reset", "state", "MXCSR_FTZ", "MXCSR_DAZ", "MXCSR_DEFAULT_CONTROL"]

MXCSR_FTZ = 1 << 15  # flush-to-zero of denormal results
MXCSR_DAZ = 1 << 6  # denormal operands read as zero
MXCSR_DEFAULT_CONTROL = 0x1F80  # round to nearest, every exception masked, FTZ and DAZ off
_MXCSR_STATUS = 0x3F  # the sticky exception flags: not a mode
_FE_DFL_ENV = ctypes.c_void_p(-1)  # glibc's FE_DFL_ENV, ((const fenv_t *) -1)
_FENV_BYTES = 64  # larger than glibc's fenv_t on any architecture (x86-64: 32)

_LIBM = None


def _libm():
    """glibc's libm, or None (another C library: nothing is changed)."""
    global _LIBM
    if _LIBM is None:
        lib = False
        if platform.system() == "Linux" and platform.libc_ver()[0] == "glibc":
            try:
                lib = ctypes.CDLL(ctypes.util.find_library("m") or "libm.so.6")
                lib.fesetenv.argtypes = [ctypes.c_void_p]
                lib.fegetenv.argtypes = [ctypes.c_void_p]
                lib.fegetround.restype = ctypes.c_int
            except (OSError, AttributeError):
                lib = False
        _LIBM = lib
    return _LIBM or None


def reset() -> bool | None:
    """Set this thread's floating-point environment to the C99 default; True when done, None where unsupported."""
    lib = _libm()
    if lib is None:
        return None
    return lib.fesetenv(_FE_DFL_ENV) == 0


def state() -> dict | None:
    """This thread's floating-point modes: ``{"rounding", "mxcsr_control", "ftz", "daz", "default"}``.

    ``rounding``: ``fegetround()``'s value (0: to nearest on x86-64 and
    aarch64); on x86-64 ``mxcsr_control`` is the MXCSR without its exception
    flags and ``ftz``/``daz`` its two bits; ``default`` whether the modes are
    :data:`MXCSR_DEFAULT_CONTROL` (x86-64) or round-to-nearest (elsewhere).
    None where unsupported.
    """
    lib = _libm()
    if lib is None:
        return None
    out = {"rounding": int(lib.fegetround())}
    if platform.machine() in ("x86_64", "AMD64"):
        env = ctypes.create_string_buffer(_FENV_BYTES)
        lib.fegetenv(env)
        # glibc's x86-64 fenv_t: the 28-byte x87 environment, then the MXCSR (unsigned int)
        mxcsr = int.from_bytes(env.raw[28:32], "little") & ~_MXCSR_STATUS
        out.update(mxcsr_control=mxcsr, ftz=bool(mxcsr & MXCSR_FTZ), daz=bool(mxcsr & MXCSR_DAZ),
                   default=mxcsr == MXCSR_DEFAULT_CONTROL and out["rounding"] == 0)
    else:
        out["default"] = out["rounding"] == 0
    return out
