"""Tests of the composite layout (``supercav_casadi.layout.Composite``).

A composite is a vector of named blocks whose offsets are derived, never
written: ``split`` and ``join`` must be exact inverses on numpy and CasADi
(SX, MX) vectors, and bad use (a missing or unknown block, a wrong size or
record count) must be refused with the block named.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from supercav_casadi.layout import DEFLECTIONS, MEMORY, STATE, Composite, Layout, Records

ONE = Layout("one", ("a",), ("1",), ("a scalar",))
C = Composite("c", plant=STATE, applied=DEFLECTIONS, empty=Layout("z", (), (), ()), buf=Records(MEMORY, 3), tail=ONE)


def test_sizes_offsets_and_names_are_derived():
    assert C.size == 12 + 6 + 0 + 27 + 1
    assert [C.offset(b) for b in C.block_names] == [0, 12, 18, 18, 45]
    assert C.span("buf") == slice(18, 45)
    assert C.block_size("buf") == 27 and C.block_layout("buf") is MEMORY
    assert C.names[:12] == STATE.names
    assert C.names[18:21] == ("buf0_xc_E", "buf0_yc_E", "buf0_zc_E")
    assert C.names[36] == "buf2_xc_E" and C.names[-1] == "a"
    assert len(C.units) == len(C.doc) == C.size
    assert C.index("delta_r1") == 14  # the flat Layout interface
    assert "buf" in repr(C) and "x3" in repr(C)


def test_numpy_round_trip_and_block_values():
    v = np.random.default_rng(0).normal(size=C.size)
    B = C.split(v)
    np.testing.assert_array_equal(B["plant"], v[:12])
    np.testing.assert_array_equal(B["applied"], v[12:18])
    assert B["empty"].shape == (0,)
    assert B["buf"].shape == (3, 9)
    np.testing.assert_array_equal(B["buf"][2], v[36:45])
    np.testing.assert_array_equal(C.join(**B), v)
    # join of numbers, lists and a records array
    w = C.join(plant=np.arange(12), applied=[1, 2, 3, 4, 5, 6], empty=[], buf=np.ones((3, 9)), tail=7.0)
    assert w.shape == (C.size,) and w[-1] == 7.0 and w[13] == 2.0


def test_numpy_history_splits_along_the_last_axis():
    H = np.arange(4 * C.size, dtype=float).reshape(4, C.size)
    B = C.split(H)
    assert B["plant"].shape == (4, 12) and B["buf"].shape == (4, 3, 9) and B["tail"].shape == (4, 1)
    np.testing.assert_array_equal(B["buf"][1, 2], H[1, 36:45])


@pytest.mark.parametrize("kind", [ca.SX, ca.MX])
def test_casadi_round_trip(kind):
    v = C.sym(kind)
    B = C.split(v)
    assert B["applied"].shape == (6, 1)
    assert isinstance(B["buf"], list) and len(B["buf"]) == 3 and B["buf"][1].shape == (9, 1)
    w = C.join(**B)
    assert isinstance(w, kind) and w.shape == (C.size, 1)
    f = ca.Function("f", [v], [w, B["buf"][2]])
    x = np.random.default_rng(1).normal(size=C.size)
    out, rec = f(x)
    np.testing.assert_array_equal(np.array(out).ravel(), x)
    np.testing.assert_array_equal(np.array(rec).ravel(), x[36:45])


def test_join_mixes_symbols_and_numbers():
    x = ca.SX.sym("x", 12)
    w = C.join(plant=x, applied=np.zeros(6), empty=ca.DM.zeros(0, 1), buf=[np.ones(9)] * 3, tail=2.0)
    assert isinstance(w, ca.SX) and w.shape == (C.size, 1)
    val = np.array(ca.Function("f", [x], [w])(np.arange(12.0))).ravel()
    assert val[5] == 5.0 and val[20] == 1.0 and val[-1] == 2.0


def test_join_refuses_missing_and_unknown_blocks():
    B = C.split(np.zeros(C.size))
    del B["applied"]
    with pytest.raises(ValueError, match=r"missing block\(s\) \['applied'\]"):
        C.join(**B)
    B["applied"] = np.zeros(6)
    with pytest.raises(ValueError, match=r"unknown block\(s\) \['extra'\]"):
        C.join(**B, extra=1.0)
    with pytest.raises(ValueError, match=r"missing block\(s\) \['plant'.*unknown block\(s\) \['x'\]"):
        C.join(x=0.0)


def test_join_refuses_wrong_sizes_naming_the_block():
    B = C.split(np.zeros(C.size))
    with pytest.raises(ValueError, match="'applied' needs 6 entries per record, got 5"):
        C.join(**(B | {"applied": np.zeros(5)}))
    with pytest.raises(ValueError, match="'buf' needs 3 records, got 2"):
        C.join(**(B | {"buf": np.zeros((2, 9))}))
    with pytest.raises(ValueError, match="'buf' needs 9 entries per record, got 8"):
        C.join(**(B | {"buf": [np.zeros(8)] * 3}))
    with pytest.raises(ValueError, match="'plant' needs 12 entries"):
        C.join(**(B | {"plant": ca.SX.sym("p", 11)}))


def test_split_refuses_a_vector_of_the_wrong_size():
    with pytest.raises(ValueError, match=f"expected {C.size} entries"):
        C.split(np.zeros(C.size - 1))
    with pytest.raises(ValueError, match=f"column of {C.size}"):
        C.split(ca.SX.sym("v", C.size + 1))


def test_construction_refuses_duplicate_names_and_bad_blocks():
    with pytest.raises(ValueError, match=r"\['a'\] occur in more than one block"):
        Composite("d", one=ONE, again=ONE)
    with pytest.raises(TypeError, match="block 'x' must be a Layout or Records"):
        Composite("d", x=3)
    with pytest.raises(ValueError, match="count must be an integer >= 1"):
        Records(MEMORY, 0)
    with pytest.raises(KeyError, match="no block 'nope'"):
        C.offset("nope")


def test_select_and_rows_agree_with_split():
    v = np.random.default_rng(2).normal(size=C.size)
    rows = C.rows("tail", "plant")  # order of the composite, not of the call
    np.testing.assert_array_equal(rows, np.r_[0:12, 45])
    S = C.select("plant", "tail")
    assert S.block_names == ("plant", "tail") and S.size == 13
    Bs, B = S.split(v[rows]), C.split(v)
    for b in S.block_names:
        np.testing.assert_array_equal(Bs[b], B[b])


def test_composites_nest():
    outer = Composite("o", inner=Composite("i", one=ONE, applied=DEFLECTIONS), plant=STATE)
    v = np.arange(outer.size, dtype=float)
    inner = outer.split(v)["inner"]
    assert outer.block_layout("inner").split(inner)["applied"][0] == 1.0

