"""The variable layout: every column of z allocated once, with its bounds, integrality and name.

CasADi's examples keep w, lbw, ubw, w0 and ``discrete`` in lockstep by
appending to all of them at once; :class:`Layout` is that discipline as an
object. A block of columns gets its CasADi SX symbol (for the rows written
symbolically) and the index array that says where each entry sits in z;
encoders that write their rows as matrices append columns without a symbol
after all symbolic ones. Nothing else counts columns.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from flightval.errors import FlightvalError


@dataclass(frozen=True)
class Block:
    """A block of columns: its SX symbol (None for columns without one) and the column of each entry.

    ``index`` has the symbol's shape; entries are numbered column by column,
    as ``casadi.vec`` stacks them.
    """

    name: str
    symbol: ca.SX | None
    index: np.ndarray


class Layout:
    """The columns of z, allocated block by block; bounds, integrality and names follow each block."""

    def __init__(self):
        self._lower, self._upper, self._integer, self._symbols = [], [], [], []
        self.blocks: list[Block] = []
        self.size = 0

    def add(self, name: str, shape: tuple[int, int], lower=-np.inf, upper=np.inf, integer: bool = False) -> Block:
        """A new block of ``shape`` (rows, columns) with an SX symbol called ``name``.

        ``lower``/``upper`` are scalars or arrays of ``shape`` (SI units of the
        variable). Symbolic blocks come before every block added by
        :meth:`add_columns`.
        """
        if self.size > self.symbolic_size:
            raise FlightvalError(f"layout: symbolic block '{name}' after columns without a symbol")
        rows, cols = shape
        try:
            lower, upper = (np.broadcast_to(bound, shape).ravel(order="F") for bound in (lower, upper))
        except ValueError:
            raise FlightvalError(f"layout: bounds of shape {np.shape(lower)} and {np.shape(upper)} do not fit "
                                 f"block '{name}' of shape {shape}") from None
        symbol = ca.SX.sym(name, rows, cols)
        self._append(Block(name, symbol, self.size + np.arange(rows * cols).reshape(cols, rows).T), lower, upper,
                     integer)
        self._symbols.append(ca.vec(symbol))
        return self.blocks[-1]

    def add_columns(self, name: str, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        """Continuous columns without a symbol (an encoder's own), bounded by ``lower``/``upper``; their indices."""
        lower = np.asarray(lower, dtype=float)
        block = Block(name, None, self.size + np.arange(lower.size))
        self._append(block, lower, np.broadcast_to(upper, lower.shape), False)
        return block.index

    def _append(self, block: Block, lower: np.ndarray, upper: np.ndarray, integer: bool) -> None:
        if lower.size != block.index.size or upper.size != block.index.size:
            raise FlightvalError(f"layout: block '{block.name}' has {block.index.size} columns but "
                                 f"{lower.size} lower and {upper.size} upper bounds")
        self.blocks.append(block)
        self._lower.append(np.array(lower, dtype=float))
        self._upper.append(np.array(upper, dtype=float))
        self._integer.append(np.full(block.index.size, integer))
        self.size += block.index.size

    @property
    def symbolic_size(self) -> int:
        """How many leading columns have a symbol (the length of :attr:`z`)."""
        return sum(b.index.size for b in self.blocks if b.symbol is not None)

    @property
    def z(self) -> ca.SX:
        """The symbolic columns stacked (CasADi's w)."""
        return ca.vertcat(*self._symbols)

    @property
    def lower(self) -> np.ndarray:
        return np.concatenate(self._lower) if self._lower else np.zeros(0)

    @property
    def upper(self) -> np.ndarray:
        return np.concatenate(self._upper) if self._upper else np.zeros(0)

    @property
    def integer(self) -> np.ndarray:
        return np.concatenate(self._integer) if self._integer else np.zeros(0, dtype=bool)

    def names(self) -> list[str]:
        """One name per column: the block's name and the entry's position within it, e.g. ``x[3,0]``."""
        names = [""] * self.size
        for block in self.blocks:
            for position, j in np.ndenumerate(block.index):
                names[j] = f"{block.name}[{','.join(map(str, position))}]"
        return names
