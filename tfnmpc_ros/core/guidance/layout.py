"""The parameter vector of an NLP by name: one definition of its layout for the build and the fill.

The transcription adds each parameter (`add(name, size)` returns its CasADi symbol) in the order the
vector holds them; the runtime fills the vector from a {name: value} mapping (`pack`), which must
name every parameter with the size it was built with: a missing, unknown or mis-sized entry is an
error, never a shifted vector. `view(p, name)` reads one parameter back.
"""

from __future__ import annotations

from typing import Mapping

import casadi as ca
import numpy as np


class LayoutError(ValueError):
    """A parameter vector that does not match its layout (a programming error, named)."""


class ParameterLayout:
    def __init__(self) -> None:
        self._slices: dict[str, slice] = {}
        self._symbols: list[ca.SX] = []
        self.size = 0

    def add(self, name: str, size: int = 1) -> ca.SX:
        """A new parameter of `size` values at the end of the vector; its symbol."""
        if name in self._slices:
            raise LayoutError(f"parameter {name!r} is in the layout already")
        symbol = ca.SX.sym(name, size)
        self._slices[name] = slice(self.size, self.size + size)
        self._symbols.append(symbol)
        self.size += size
        return symbol

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._slices)

    def symbol(self) -> ca.SX:
        """The whole vector p, the NLP's "p"."""
        return ca.vertcat(*self._symbols)

    def size_of(self, name: str) -> int:
        s = self._slices[name]
        return s.stop - s.start

    def pack(self, values: Mapping[str, object]) -> np.ndarray:
        """p from {name: value} (scalars or arrays of the parameter's size)."""
        missing = [n for n in self._slices if n not in values]
        unknown = [n for n in values if n not in self._slices]
        if missing or unknown:
            raise LayoutError(f"parameter vector: missing {missing}, unknown {unknown} (layout: {list(self.names)})")
        p = np.empty(self.size)
        for name, where in self._slices.items():
            v = np.asarray(values[name], dtype=float).reshape(-1)
            if v.size != where.stop - where.start:
                raise LayoutError(f"parameter {name!r} has {v.size} values; the layout holds "
                                  f"{where.stop - where.start}")
            p[where] = v
        return p

    def view(self, p: np.ndarray, name: str) -> np.ndarray:
        """The values of parameter `name` in the vector p."""
        if np.size(p) != self.size:
            raise LayoutError(f"parameter vector has {np.size(p)} values; the layout holds {self.size}")
        return np.asarray(p)[self._slices[name]]
