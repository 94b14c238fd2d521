"""Reading YAML input within bounds: file size and kind, aliases, nesting, integers, merge keys.

:func:`read_text` reads a file only if it is a regular file no larger than a
limit (a FIFO, a device such as ``/dev/zero``, a socket or a directory is
refused before it is read; opening never blocks). :class:`BoundedLoader` is
PyYAML's safe loader (libyaml's parser when present, the same safe subset)
with these limits checked on the composed document before anything is
constructed:

* at most :data:`MAX_ALIASES` alias uses, and at most :data:`MAX_NODES`
  nodes once every alias is expanded (a "billion laughs" document of a few
  hundred bytes is refused at once instead of being expanded);
* no recursive alias, at most :data:`MAX_DEPTH` levels of nesting;
* integers of at most :data:`MAX_INT_DIGITS` digits (a 400-digit number
  would overflow a float later).

Numbers such as ``1e9`` and ``1e-3`` are floats (YAML 1.2's rule; YAML 1.1, and so
PyYAML alone, reads them as strings unless written ``1.0e+9``).

Mappings remember the line of each key (``.lines``) and their own (``.line``),
sequences likewise; a key given twice is an error; YAML merge keys
(``<<: *defaults``, or a list of such mappings) are supported with YAML 1.1's
rules: keys written in the mapping win over merged ones, and among several
merged mappings the earlier one wins. Every problem is a :class:`YamlLimitError`
or a ``yaml.YAMLError`` with a mark.
"""

from __future__ import annotations

import os
import re
import stat

import yaml

from fwformation.errors import InputFileError, YamlLimitError

__all__ = ["MAX_ALIASES", "MAX_NODES", "MAX_DEPTH", "MAX_INT_DIGITS", "YamlLimitError", "InputFileError",
           "read_text", "BoundedLoader", "LineMap", "LineList"]

MAX_ALIASES = 100_000
MAX_NODES = 5_000_000
MAX_DEPTH = 100
MAX_INT_DIGITS = 30

_MERGE_TAG = "tag:yaml.org,2002:merge"


def _kind_of_mode(mode: int) -> str:
    for test, what in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return what
    return "not a regular file"


def read_text(path, max_bytes: int, what: str = "file", flag: str | None = None) -> str:
    """The UTF-8 text of a regular file of at most ``max_bytes``; :class:`InputFileError` otherwise.

    ``flag`` names the command-line option that raises the limit (said in the message).
    """
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise InputFileError("no such file") from None
    except IsADirectoryError:
        raise InputFileError(f"is a directory, not a {what}") from None
    except OSError as exc:
        raise InputFileError(f"cannot read: {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = _kind_of_mode(st.st_mode)
            raise InputFileError(f"is {kind}, not a {what}" if kind.startswith("a") else f"is {kind}")
        if st.st_size > max_bytes:
            more = f" ({flag} raises the limit)" if flag else ""
            raise InputFileError(f"is {_mb(st.st_size)}, more than the {_mb(max_bytes)} a {what} may have{more}")
        chunks, total = [], 0
        while True:  # read at most max_bytes + 1: a file that grows while read is still bounded
            b = os.read(fd, min(1 << 20, max_bytes + 1 - total))
            if not b:
                break
            chunks.append(b)
            total += len(b)
            if total > max_bytes:
                raise InputFileError(f"is more than the {_mb(max_bytes)} a {what} may have")
    except OSError as exc:
        raise InputFileError(f"cannot read: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    try:
        return b"".join(chunks).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputFileError(f"is not UTF-8 text (byte {exc.start})") from None


def _mb(n: int) -> str:
    return f"{n / 1e6:.3g} MB" if n >= 1e5 else f"{n} bytes"


class LineMap(dict):
    """A mapping from YAML: ``lines`` key -> line, ``line`` its own (1-based)."""

    lines: dict
    line: int


class LineList(list):
    """A sequence from YAML: ``lines`` per item, ``line`` its own (1-based)."""

    lines: list
    line: int


_Base = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml when present: the same safe subset, faster


class BoundedLoader(_Base):
    """The safe loader with the module's limits, line numbers, duplicate-key errors and merge keys."""

    def get_single_data(self):
        """The document's data after :func:`check_graph` has bounded its aliases and depth; None for an empty document. Raises what ``check_graph`` raises."""
        node = self.get_single_node()
        if node is None:
            return None
        check_graph(node)
        return self.construct_document(node)


def check_graph(root) -> None:
    """Refuse a composed document beyond the limits (iteratively: no recursion on the document's depth)."""
    sizes: dict = {}  # id(node) -> expanded size
    state: dict = {}  # id(node) -> 1 on the path, 2 done
    uses = 0
    stack = [(root, 0, False)]
    while stack:
        node, depth, post = stack.pop()
        key = id(node)
        if post:
            total = 1
            for child in _children(node):
                total += sizes[id(child)]
            if total > MAX_NODES:
                raise YamlLimitError(f"YAML: the document expands to more than {MAX_NODES:,} nodes (aliases)", _line(node))
            sizes[key] = total
            state[key] = 2
            continue
        st = state.get(key)
        if st == 2:
            uses += 1
            if uses > MAX_ALIASES:
                raise YamlLimitError(f"YAML: more than {MAX_ALIASES:,} alias uses", _line(node))
            continue
        if st == 1:
            raise YamlLimitError("YAML: a recursive alias (a node that contains itself)", _line(node))
        if depth + 1 > MAX_DEPTH:  # the top node is level 1
            raise YamlLimitError(f"YAML: nested more than {MAX_DEPTH} levels deep", _line(node))
        if isinstance(node, yaml.ScalarNode):
            if node.tag == "tag:yaml.org,2002:int":
                digits = sum(c.isdigit() for c in node.value)
                if digits > MAX_INT_DIGITS:
                    raise YamlLimitError(f"YAML: an integer of {digits} digits (at most {MAX_INT_DIGITS})", _line(node))
            sizes[key] = 1
            state[key] = 2
            continue
        state[key] = 1
        stack.append((node, depth, True))
        for child in reversed(_children(node)):
            stack.append((child, depth + 1, False))


def _children(node) -> list:
    if isinstance(node, yaml.MappingNode):
        return [x for pair in node.value for x in pair]
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    return []


def _line(node):
    mark = getattr(node, "start_mark", None)
    return mark.line + 1 if mark is not None else None


def _construct_map(loader, node):
    out = LineMap()
    out.lines, out.line = {}, node.start_mark.line + 1
    merged: list = []
    for knode, vnode in node.value:
        if knode.tag == _MERGE_TAG:
            sources = vnode.value if isinstance(vnode, yaml.SequenceNode) else [vnode]
            for src in sources:
                if not isinstance(src, yaml.MappingNode):
                    raise yaml.constructor.ConstructorError(
                        None, None, "a merge key (<<) takes a mapping or a list of mappings", src.start_mark)
                merged.append(loader.construct_object(src, deep=True))
            continue
        key = loader.construct_object(knode, deep=True)
        if not isinstance(key, (str, int, float, bool)) or key is None:
            raise yaml.constructor.ConstructorError(None, None, f"unsupported key {_short(key)}", knode.start_mark)
        if key in out:
            raise yaml.constructor.ConstructorError(None, None, f"duplicate key {_short(key)}", knode.start_mark)
        out[key] = loader.construct_object(vnode, deep=True)
        out.lines[key] = knode.start_mark.line + 1
    for src in merged:  # written keys first, then the merged ones, the earlier mapping winning
        for key, value in src.items():
            if key not in out:
                out[key] = value
                out.lines[key] = getattr(src, "lines", {}).get(key, out.line)
    return out


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else f"{text[:60]}... ({len(text)} characters)"


def _construct_seq(loader, node):
    out = LineList(loader.construct_object(v, deep=True) for v in node.value)
    out.lines = [v.start_mark.line + 1 for v in node.value]
    out.line = node.start_mark.line + 1
    return out


# YAML 1.2's floats without a dot or an exponent sign (1e9, 1e-3, 2.5E6), which YAML 1.1 (PyYAML) reads as strings
BoundedLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))
BoundedLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_map)
BoundedLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, _construct_seq)
