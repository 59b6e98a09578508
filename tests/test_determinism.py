"""A robustness run is the same bits wherever and whenever it runs.

A study re-runs its failed runs for their series and stops with
``SeriesMismatch`` if a re-run's row is not the stored one bit for bit, so one
run must give the same row and the same float64 series in any process of the
machine: in a fresh interpreter, in a forked batch worker, after any amount of
other work in that process (other runs leave other contents in the reused
work arrays, the heap and the stack), and whatever floating-point modes a
library loaded earlier left behind.

The run: 1.5 s of the Section 4.2 disturbed circle (at the maximum steady yaw
rate less 1 deg/s, the paper's disturbance) on the robustness study's loop
(free vehicle parameters and noise level, so yaw-rate noise from its seed;
model mismatch; the C allocator inside the compiled chunk; two chunks of 1000
steps, the second padded), sample 0 of the shipped uncertainty's Latin
hypercube (seed 0). That run saturates the fins in most of its steps (about
1270 of 1500 allocation failures), so the allocator's saturated branches and
its second start run as well; 1.5 s of the Section 4.3 path saturates in none
of 40 samples. By default it is repeated 10 times: 4 in two fresh
interpreters (twice each, after 0 to 2 other runs), 6 in two forked batch
workers interleaved with 2 other runs. ``SUPERCAV_FULL_TESTS=1`` repeats it
50 times: 25 in five fresh interpreters (five times each), 25 in the two
forked workers interleaved with 9 other runs. The runs and their order are
fixed (no random choice), so a failure reproduces. Every repetition must
give the digest of the reference run made here: SHA-256 of the row (every
column but the wall time, floats as ``repr``) and of every series array.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import shutil
import subprocess
import sys
import textwrap
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from supercav_casadi.simulation import fpenv
from supercav_casadi.simulation.scenario import load_scenario
from supercav_casadi.studies import robustness as rb, sampling, uncertainty
from supercav_casadi.studies.batch import run_batch
from supercav_casadi.studies.series import SERIES_YES

from helpers import fast_or_full

needs_cc = pytest.mark.skipif(not (shutil.which("gcc") or shutil.which("cc")),
                              reason="the compiled fast path needs a C compiler (gcc or cc) on PATH")
MANEUVER, DURATION_S = "disturbed-circle", 1.5
RUN = 0  # sample and noise seed of the repeated run
OTHERS = (1, 2, 3, 4, 5, 6, 7)  # the other samples, run in between (four stop early: other lengths of work)
N_FRESH, REPEATS_EACH = fast_or_full((2, 2), (5, 5))
N_FORKED = fast_or_full(6, 25)


def digest(row: dict, series: dict) -> str:
    """SHA-256 of a stored row (but its wall time) and of its series arrays (name, dtype, shape, bytes)."""
    h = hashlib.sha256()
    h.update(json.dumps({k: v for k, v in row.items() if k != "wall_time_s"}, sort_keys=True).encode())
    for k in sorted(series):
        a = np.ascontiguousarray(series[k])
        h.update(f"{k}:{a.dtype.str}:{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _samples():
    return sampling.sample(uncertainty.load_uncertainty(), 8, 0, "lhs")


# the fresh interpreter: the same worker built from the cached library, the run repeated after other runs
FRESH = textwrap.dedent("""
    import json, sys
    sys.path.insert(0, {tests!r})
    import test_determinism as td
    from supercav_casadi.model import VehicleModel
    from supercav_casadi.simulation.scenario import load_scenario
    from supercav_casadi.studies import robustness as rb, uncertainty
    from supercav_casadi.studies.runfolder import run_arrays
    from supercav_casadi.studies.series import SERIES_YES
    model = VehicleModel.from_file()
    sc = rb.robustness_scenario(model, load_scenario(), td.MANEUVER, duration=td.DURATION_S)
    make = rb.RobustnessMaker(model, sc, uncertainty.load_uncertainty(), False, build_dir={build!r})
    one, s, out = make(), td._samples(), []
    for k in range({repeats}):
        for j in td.OTHERS[({start} + k) % 5:][:({start} + k) % 3]:  # 0 to 2 other runs before each
            one((j, j, [float(v) for v in s[j]], SERIES_YES))
        row, series = one((td.RUN, td.RUN, [float(v) for v in s[td.RUN]], SERIES_YES))
        out.append(td.digest(row, series))
    print(json.dumps(out))
""")


@pytest.fixture(scope="module")
def maker(model, build_dir):
    """The study's make_worker for the short disturbed circle, its worker built (and compiled, once) here."""
    sc = rb.robustness_scenario(model, load_scenario(), MANEUVER, duration=DURATION_S)
    unc = uncertainty.load_uncertainty()
    parent = rb.RobustnessWorker(model, sc, unc, False, build_dir)
    return rb.RobustnessMaker(model, sc, unc, False, build_dir=build_dir, prebuilt=parent)


@pytest.fixture(scope="module")
def reference(maker):
    """The run's digest in this process, and the run itself (row, series)."""
    s = _samples()
    row, series = maker()((RUN, RUN, [float(v) for v in s[RUN]], SERIES_YES))
    assert row["saturated_steps"] + row["allocation_failures"] > 1000  # the saturated allocation (second start) is exercised
    assert series["x"].shape[0] == int(round(DURATION_S / 1e-3)) + 1
    return digest(row, series), row, series


@needs_cc
def test_one_run_is_the_same_bits_in_fresh_interpreters_and_forked_workers(maker, reference, build_dir):
    ref = reference[0]
    here = os.path.dirname(os.path.abspath(__file__))
    # the build is cached by the fixture: the fresh interpreters only load it
    env = dict(os.environ, PYTHONHASHSEED="random")

    def fresh(start):
        code = FRESH.format(tests=here, build=str(build_dir), repeats=REPEATS_EACH, start=start)
        p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600)
        assert p.returncode == 0, p.stderr[-2000:]
        return json.loads(p.stdout.strip().splitlines()[-1])

    with ThreadPoolExecutor(2) as ex:
        fresh_digests = [d for ds in ex.map(fresh, range(N_FRESH)) for d in ds]
    assert len(fresh_digests) == N_FRESH * REPEATS_EACH

    # forked batch workers (the study's executor), the repeated run interleaved with other runs
    s = _samples()
    tasks, k = [], 0
    for n in range(N_FORKED):
        tasks.append((f"run-{n}", (RUN, RUN, [float(v) for v in s[RUN]], SERIES_YES)))
        if n % 3 == 0:
            j = OTHERS[k % len(OTHERS)]
            k += 1
            tasks.append((f"other-{n}", (j, j, [float(v) for v in s[j]], SERIES_YES)))
    forked = []
    run_batch(tasks, maker, lambda tid, res: forked.append(digest(*res)) if tid.startswith("run-") else None,
              workers=2)
    assert len(forked) == N_FORKED

    got = fresh_digests + forked
    bad = [d for d in got if d != ref]
    assert not bad, f"{len(bad)} of {len(got)} repetitions differ from the reference run ({len(set(bad))} other digests)"


def _set_ftz_daz():
    """Set flush-to-zero and denormals-are-zero in this thread, as a library built with -ffast-math does."""
    libm = ctypes.CDLL("libm.so.6")
    env = ctypes.create_string_buffer(64)
    libm.fegetenv(env)
    raw = bytearray(env.raw)
    mx = int.from_bytes(raw[28:32], "little") | fpenv.MXCSR_FTZ | fpenv.MXCSR_DAZ
    raw[28:32] = mx.to_bytes(4, "little")
    env2 = ctypes.create_string_buffer(bytes(raw), 64)
    libm.fesetenv(env2)


@needs_cc
@pytest.mark.skipif(fpenv.state() is None or "ftz" not in (fpenv.state() or {}),
                    reason="reads and sets the MXCSR through glibc on x86-64")
def test_a_run_starts_in_the_default_floating_point_modes_whatever_was_set_before(maker, reference):
    _set_ftz_daz()
    try:
        st = fpenv.state()
        assert st["ftz"] and st["daz"] and not st["default"]
        assert np.float64(1e-310) * 1.0 == 0.0  # the modes act: a denormal is flushed
        s = _samples()
        row, series = maker()((RUN, RUN, [float(v) for v in s[RUN]], SERIES_YES))
        assert fpenv.state()["default"]  # simulate reset them before the trim and the loop
        assert np.float64(1e-310) * 1.0 == 1e-310
        assert digest(row, series) == reference[0]
    finally:
        fpenv.reset()


def test_reset_gives_the_c99_default_environment():
    st = fpenv.state()
    if st is None:
        assert fpenv.reset() is None  # not glibc: nothing is touched
        return
    assert fpenv.reset() is True
    st = fpenv.state()
    assert st["default"] and st["rounding"] == 0
    if "mxcsr_control" in st:
        assert st["mxcsr_control"] == fpenv.MXCSR_DEFAULT_CONTROL and not st["ftz"] and not st["daz"]
