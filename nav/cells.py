"""Place cells: a regular grid of square cells over the workspace (DSL Sec. III: 30 m x 30 m).

The visual place classifier's classes are the cells; the diagnoser's map is per cell. Cells are
numbered row by row from the grid's lower-left corner: `index = iy * nx + ix`. Pure numpy, so the
navigators, the diagnoser, the scenes and the metrics share one definition.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from nav.errors import ConfigError

CELL_M = 30.0
"""DSL Sec. III: "cells measuring 30 m x 30 m"."""


@dataclass(frozen=True)
class CellGrid:
    """`shape` = (nx, ny) cells of side `size` m, the lower-left corner of cell 0 at `origin` (x, y) m."""

    origin: tuple[float, float]
    shape: tuple[int, int]
    size: float = CELL_M  # DSL Sec. III

    def __post_init__(self) -> None:
        if len(self.origin) != 2 or not all(np.isfinite(v) for v in self.origin):
            raise ConfigError(f"cell grid origin must be (x, y) in metres, got {self.origin!r}")
        if len(self.shape) != 2 or not all(isinstance(n, (int, np.integer)) and n >= 1 for n in self.shape):
            raise ConfigError(f"cell grid shape must be (nx, ny) positive integers, got {self.shape!r}")
        if not (np.isfinite(self.size) and self.size > 0):
            raise ConfigError(f"cell grid size must be a positive cell side in metres, got {self.size!r}")
        object.__setattr__(self, "origin", (float(self.origin[0]), float(self.origin[1])))
        object.__setattr__(self, "shape", (int(self.shape[0]), int(self.shape[1])))

    @property
    def n_cells(self) -> int:
        return self.shape[0] * self.shape[1]

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """Cell index of each point of `xy` (..., 2) m; -1 where a point lies outside the grid."""
        p = np.asarray(xy, dtype=float)
        ij = np.floor((p - np.asarray(self.origin)) / self.size).astype(int)
        nx, ny = self.shape
        inside = (ij[..., 0] >= 0) & (ij[..., 0] < nx) & (ij[..., 1] >= 0) & (ij[..., 1] < ny)
        return np.where(inside, ij[..., 1] * nx + ij[..., 0], -1)

    def check(self, cell: int, field: str = "cell") -> int:
        """`cell` as an int, or ConfigError naming `field` when the grid has no such cell."""
        if isinstance(cell, bool) or not isinstance(cell, (int, np.integer)) or not 0 <= cell < self.n_cells:
            raise ConfigError(f"{field}: {cell!r} is not a cell of this {self.shape[0]} x {self.shape[1]} grid: "
                              f"use an index in 0..{self.n_cells - 1} (index = iy * {self.shape[0]} + ix)")
        return int(cell)

    def rect(self, cell: int) -> tuple[float, float, float, float]:
        """The cell's rectangle (x0, y0, x1, y1), m."""
        c = self.check(cell)
        ix, iy = c % self.shape[0], c // self.shape[0]
        x0, y0 = self.origin[0] + ix * self.size, self.origin[1] + iy * self.size
        return x0, y0, x0 + self.size, y0 + self.size

    def centre(self, cell: int) -> np.ndarray:
        """The cell's centre (x, y), m."""
        x0, y0, x1, y1 = self.rect(cell)
        return np.array([(x0 + x1) / 2, (y0 + y1) / 2])

    def cells_in_rect(self, rect: tuple[float, float, float, float]) -> list[int]:
        """Cells whose area overlaps the rectangle (x0, y0, x1, y1) by more than a touch."""
        x0, y0, x1, y1 = rect
        eps = 1e-9
        lo = np.floor((np.array([x0, y0]) - self.origin) / self.size + eps).astype(int)
        hi = np.ceil((np.array([x1, y1]) - self.origin) / self.size - eps).astype(int) - 1
        lo, hi = np.maximum(lo, 0), np.minimum(hi, np.array(self.shape) - 1)
        return [int(iy * self.shape[0] + ix) for iy in range(lo[1], hi[1] + 1) for ix in range(lo[0], hi[0] + 1)]

    def as_dict(self) -> dict[str, Any]:
        return {"origin": list(self.origin), "shape": list(self.shape), "size": self.size}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CellGrid:
        return cls(tuple(d["origin"]), tuple(d["shape"]), float(d.get("size", CELL_M)))
