"""Every public function, class and method of the package has a docstring.

Public: a name without a leading underscore, in a module whose dotted path has no part with one
(``fwformation._kernel_cache`` is private as a whole). Methods count when their class is public;
dunder methods other than ``__init__`` are left to the class's docstring, and ``__init__`` to it
too (numpydoc documents the constructor's parameters on the class). The walk reads the source
with :mod:`ast`, so a decorator (``@njit``, ``@dataclass``, ``@property``) does not hide a gap.
"""

from __future__ import annotations

import ast
from pathlib import Path

import fwformation

ROOT = Path(fwformation.__file__).resolve().parent


def _public_modules():
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if any(p.startswith("_") for p in parts):
            continue
        yield ".".join(parts), path


def _missing(tree: ast.Module, modname: str):
    out = []
    if ast.get_docstring(tree) is None:
        out.append(f"{modname} (module)")
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and not node.name.startswith("_"):
            if ast.get_docstring(node) is None:
                out.append(f"{modname}.{node.name}")
            if isinstance(node, ast.ClassDef):
                for sub in node.body:
                    if (isinstance(sub, (ast.FunctionDef, ast.AsyncFunctionDef)) and not sub.name.startswith("_")
                            and ast.get_docstring(sub) is None):
                        out.append(f"{modname}.{node.name}.{sub.name}")
    return out


def undocumented() -> list:
    """The dotted names of the public functions, classes and methods without a docstring."""
    names = []
    for modname, path in _public_modules():
        names += _missing(ast.parse(path.read_text(), str(path)), modname)
    return names


def test_the_walk_finds_a_gap_and_skips_private_names():
    src = ("'''m'''\ndef f():\n    pass\ndef _g():\n    pass\nclass C:\n    '''c'''\n    def m(self):\n        pass\n"
           "    def _p(self):\n        pass\n    @property\n    def q(self):\n        '''q'''\n")
    assert _missing(ast.parse(src), "x") == ["x.f", "x.C.m"]
    assert _missing(ast.parse("def h():\n    '''h'''\n"), "y") == ["y (module)"]


def test_every_public_name_has_a_docstring():
    missing = undocumented()
    assert not missing, f"{len(missing)} public names without a docstring:\n  " + "\n  ".join(missing)
