"""The fast lane's argument list (fwformation.backends.jsbsim.lane.ARGS): one declaration, table and unpacking from it.

The table the lane fills and the entry point's unpacking are generated from ``ARGS``; these tests check
that they agree with each other and with the kernel's parameters, and that a list out of step with the
kernel, or an array of the wrong kind, is refused before anything is run.
"""

from __future__ import annotations

import ast
import inspect

import numpy as np
import pytest

from fwformation.backends.jsbsim import lane as L
from fwformation.sim.knowledge import _dummy_arrays


def _array(kind):
    dt = {"i": np.int64, "f": np.float64, "b": np.bool_, "g": np.float32}[kind[0]]
    return np.zeros((2,) * int(kind[1]), dtype=dt)


def _args():
    out = {}
    for name, kind in L.ARGS:
        if kind == "s":
            out[name] = 12345
        elif kind == "kt":
            out[name] = _dummy_arrays()
        else:
            out[name] = _array(kind)
    return out


def test_args_are_the_kernels_parameters_in_order():
    tick = list(inspect.signature(L._tick.py_func).parameters)
    assert tick == [name for name, _kind in L.ARGS]
    begin = list(inspect.signature(L._begin_step.py_func).parameters)
    assert set(begin) <= set(tick)


def test_the_generated_unpacking_reads_each_argument_from_its_own_slot_with_its_kind():
    tree = ast.parse(L._entry_source())
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)
             and n.func.id in ("_tick", "_begin_step")]
    assert {c.func.id for c in calls} == {"_tick", "_begin_step"}
    n_kt = len(_dummy_arrays())
    for call in calls:
        params = list(inspect.signature(getattr(L, call.func.id).py_func).parameters)
        assert len(call.args) == len(params)
        for p, arg in zip(params, call.args):
            kind = dict(L.ARGS)[p]
            if kind == "kt":  # a tuple of the knowledge arrays, in their slots
                assert isinstance(arg, ast.Tuple) and len(arg.elts) == n_kt
                subs = [(f"{p}[{q}]", e) for q, e in enumerate(arg.elts)]
            else:
                subs = [(p, arg)]
            for name, e in subs:
                slot, want = L._SLOT_OF[name], L._KIND_OF[name]
                if want == "s":  # an address: the slot's first word
                    assert isinstance(e, ast.Subscript) and e.slice.value == L._OFFS[slot]
                else:
                    assert isinstance(e, ast.Call) and e.func.id == f"_{want}"
                    assert e.args[1].value == L._OFFS[slot]


def test_the_table_holds_each_array_where_the_unpacking_reads_it():
    args = _args()
    tab, keep = L._argument_table(args)
    assert tab.shape == (L._TABLE_LEN,)
    for name, kind, slot in L._FLAT:
        base = name.split("[")[0]
        x = args[base][int(name[len(base) + 1:-1])] if "[" in name else args[base]
        o = L._OFFS[slot]
        if kind == "s":
            assert tab[o] == x
        else:
            assert tab[o] == x.ctypes.data
            assert list(tab[o + 1:o + 1 + x.ndim]) == list(x.shape)
            assert any(y is x for y in keep)
    # the slots are the flattened list's positions, every one used once, and the table's words are
    # each argument's own: every word written belongs to exactly one argument
    assert sorted(L._SLOT_OF.values()) == list(range(L._NARGS))
    owner = np.full(L._TABLE_LEN, -1)
    for _name, kind, slot in L._FLAT:
        width = 1 if kind == "s" else 1 + int(kind[1])
        o = L._OFFS[slot]
        assert (owner[o:o + width] == -1).all()
        owner[o:o + width] = slot
    assert (owner >= 0).all()


def test_a_missing_or_unknown_argument_is_refused():
    args = _args()
    del args["raw"]
    with pytest.raises(TypeError, match="raw"):
        L._argument_table(args)
    args = _args()
    args["extra"] = np.zeros(3)
    with pytest.raises(TypeError, match="extra"):
        L._argument_table(args)


@pytest.mark.parametrize("name, bad", [("raw", np.zeros((2, 2), dtype=np.float32)),  # wrong dtype
                                       ("R_path", np.zeros((2, 2))),  # wrong dimensions
                                       ("surf", np.zeros((4, 4))[:, ::2])])  # not contiguous
def test_an_array_of_the_wrong_kind_is_refused_by_name(name, bad):
    args = _args()
    args[name] = bad
    with pytest.raises(TypeError, match=rf"\({name}\)"):
        L._argument_table(args)


def test_a_list_out_of_step_with_the_kernel_fails_before_anything_runs(monkeypatch):
    names = list(L.ARGS)
    names[6], names[7] = names[7], names[6]  # two arguments swapped: raw and cols
    monkeypatch.setattr(L, "ARGS", tuple(names))
    with pytest.raises(TypeError, match="_tick's parameters"):
        L._entry_source()
    monkeypatch.setattr(L, "ARGS", tuple(n for n in L.ARGS if n[0] != "src_ff"))
    with pytest.raises(TypeError):
        L._entry_source()
