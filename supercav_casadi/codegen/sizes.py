"""Sizes and stack depth of a Cortex-M7 build, read from the build's own outputs.

What ``make`` leaves in a ``--target cortex-m7`` folder (allocator or controller) is
read here, never typed: section sizes from ``arm-none-eabi-size`` (Berkeley format:
``.text`` includes the read-only constants), symbol sizes from ``arm-none-eabi-nm -S``
(which part of the ELF is the stub's test data, how big the stub's workspace is), and
the worst stack path from the call graphs GCC writes with ``-fcallgraph-info=su``
(``.ci`` files: one node per function with its static frame in bytes, one edge per
call). ``scripts/doc_numbers.py`` writes what these give into ``docs/numbers.json``;
the tests compare a fresh build with it.

Functions outside the graph (newlib's ``sin``, ``cos``, ``sqrt`` and libgcc, linked
from prebuilt archives without ``.ci`` files) count 0 bytes here and are listed as
``external`` so a reader sees what the depth leaves out.
"""

from __future__ import annotations

import re
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["section_sizes", "symbol_sizes", "CallGraph", "StackPath", "case_array_bytes"]

# the stubs' test data: the arrays of the shipped cases (alloc_cases.h, ctrl_cases.h)
CASE_ARRAYS = frozenset({"alloc_x", "alloc_tau", "alloc_prev", "alloc_ref", "alloc_ref_obj", "cl_x", "cl_tau",
                         "cl_prev", "cl_next", "cl_roll", "ctrl_x", "ctrl_t", "ctrl_delta", "ctrl_command"})


def section_sizes(folder: str | Path, files, size_tool: str = "arm-none-eabi-size") -> dict:
    """``{file: {"text": .., "data": .., "bss": ..}}`` [bytes] from ``size`` (Berkeley format)."""
    out = subprocess.run([size_tool, "--", *files], cwd=folder, capture_output=True, text=True, check=True).stdout
    sizes = {}
    for ln in out.splitlines()[1:]:
        f = ln.split()
        if len(f) == 6 and f[0].isdigit():
            sizes[f[5]] = {"text": int(f[0]), "data": int(f[1]), "bss": int(f[2])}
    return sizes


def symbol_sizes(elf: str | Path, nm_tool: str = "arm-none-eabi-nm") -> dict:
    """``{symbol: size}`` [bytes] of the sized symbols of ``elf`` (``nm -S``)."""
    out = subprocess.run([nm_tool, "-S", "--", str(elf)], capture_output=True, text=True, check=True).stdout
    sizes = {}
    for ln in out.splitlines():
        f = ln.split()
        if len(f) == 4:
            sizes[f[3]] = int(f[1], 16)
    return sizes


def case_array_bytes(symbols: dict) -> int:
    """Bytes of the stub's test-case arrays among ``symbols`` (:data:`CASE_ARRAYS`)."""
    return sum(v for k, v in symbols.items() if k in CASE_ARRAYS)


@dataclass
class StackPath:
    """The deepest call chain from a root: total static frames [bytes] and the chain."""

    bytes: int
    chain: list = field(default_factory=list)  # (function, frame bytes), root first
    external: list = field(default_factory=list)  # callees outside the graph (counted 0)


_NODE = re.compile(r'node: \{ title: "([^"]+)" label: "[^"\\]*(?:\\n[^"\\]*)*?\\n(\d+) bytes \((\w+)\)')
_EXT = re.compile(r'node: \{ title: "([^"]+)" label: "[^"]*" shape : ellipse')
_EDGE = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')


_CLONE = re.compile(r"(\.(?:constprop|isra|part|cold|lto_priv)(?:\.\d+)?)+$")


def _unclone(name: str) -> str:
    """A function's name without GCC's clone suffix (``ext_solve.constprop.0`` is ``ext_solve``):
    a clone stands for its function in the graph (the deeper frame of the two is kept)."""
    return _CLONE.sub("", name)


class CallGraph:
    """The call graph of the ``.ci`` files of a folder (GCC ``-fcallgraph-info=su``).

    A static function's node is titled ``file.c:name``, an external one ``name``; an
    edge to ``name`` from another file resolves to the node of that name. A frame that is
    not ``static`` (``dynamic``: alloca or VLAs) makes :meth:`worst` refuse.
    """

    def __init__(self, folder: str | Path):
        self.frames, self.kind, self.edges, self.external = {}, {}, {}, set()
        files = sorted(Path(folder).glob("*.ci"))
        if not files:
            raise FileNotFoundError(f"no .ci call graphs in {folder} (built without -fcallgraph-info=su?)")
        for ci in files:
            text = ci.read_text()
            for name, size, kind in _NODE.findall(text):
                name = _unclone(name)
                if int(size) >= self.frames.get(name, -1):
                    self.frames[name], self.kind[name] = int(size), kind
            self.external.update(_unclone(n) for n in _EXT.findall(text))
            for a, b in _EDGE.findall(text):
                self.edges.setdefault(_unclone(a), []).append(_unclone(b))
        self.external -= set(self.frames)

    def _resolve(self, name: str) -> str:
        if name in self.frames:
            return name
        bare = name.split(":")[-1]
        return bare if bare in self.frames else name

    def worst(self, root: str) -> StackPath:
        """The deepest chain of static frames from ``root`` (recursion is refused)."""
        memo: dict = {}

        def walk(n, stack):
            n = self._resolve(n)
            if n in stack:
                raise ValueError(f"recursion through {n}: the stack depth is not bounded by the graph")
            if n in memo:
                return memo[n]
            if n not in self.frames:
                memo[n] = StackPath(0, [], [n.split(":")[-1]])
                return memo[n]
            if self.kind[n] != "static":
                raise ValueError(f"{n} has a {self.kind[n]} frame: its depth is not known at compile time")
            best, ext = StackPath(0, [], []), set()
            for c in dict.fromkeys(self.edges.get(n, ())):
                p = walk(c, stack | {n})
                ext.update(p.external)
                if p.bytes > best.bytes or not best.chain:
                    best = p
            memo[n] = StackPath(self.frames[n] + best.bytes, [(n.split(":")[-1], self.frames[n])] + best.chain,
                                sorted(ext))
            return memo[n]

        if self._resolve(root) not in self.frames:
            raise KeyError(f"{root} is not in the call graph")
        return walk(root, frozenset())
