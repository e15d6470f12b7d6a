"""A uniform 2D grid over (position error r, velocity v), and bilinear lookups on it.

Values live on the nodes; ``values[i, j]`` is at (r[i], v[j]).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse


@dataclass(frozen=True)
class Grid2D:
    """Nodes r_i = r_min + i dr (i < n_r) and v_j = v_min + j dv (j < n_v)."""

    r_min: float
    r_max: float
    n_r: int
    v_min: float
    v_max: float
    n_v: int

    def __post_init__(self) -> None:
        if self.n_r < 3 or self.n_v < 3 or not (self.r_min < self.r_max and self.v_min < self.v_max):
            raise ValueError(f"degenerate grid {self}")

    @classmethod
    def symmetric(cls, r_half: float, v_half: float, n_r: int, n_v: int | None = None) -> "Grid2D":
        return cls(-r_half, r_half, n_r, -v_half, v_half, n_v if n_v is not None else n_r)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.n_r, self.n_v)

    @property
    def dr(self) -> float:
        return (self.r_max - self.r_min) / (self.n_r - 1)

    @property
    def dv(self) -> float:
        return (self.v_max - self.v_min) / (self.n_v - 1)

    @property
    def r(self) -> np.ndarray:
        return np.linspace(self.r_min, self.r_max, self.n_r)

    @property
    def v(self) -> np.ndarray:
        return np.linspace(self.v_min, self.v_max, self.n_v)

    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """(R, V) arrays of shape ``self.shape``."""
        return np.meshgrid(self.r, self.v, indexing="ij")

    def interpolation_matrix(self, r: np.ndarray, v: np.ndarray) -> tuple[scipy.sparse.csr_matrix, np.ndarray]:
        """Sparse M with (M @ values.ravel())[k] = bilinear value at (r[k], v[k]).

        Points outside the grid are clamped onto its edge; the second output flags them,
        with how far outside they are, in cells (0 for points inside).
        """
        r = np.asarray(r, dtype=float).ravel()
        v = np.asarray(v, dtype=float).ravel()
        fi = (r - self.r_min) / self.dr
        fj = (v - self.v_min) / self.dv
        outside = np.maximum(np.maximum(-fi, fi - (self.n_r - 1)), 0.0) + np.maximum(
            np.maximum(-fj, fj - (self.n_v - 1)), 0.0
        )
        fi = np.clip(fi, 0.0, self.n_r - 1)
        fj = np.clip(fj, 0.0, self.n_v - 1)
        i0 = np.minimum(np.floor(fi).astype(np.int64), self.n_r - 2)
        j0 = np.minimum(np.floor(fj).astype(np.int64), self.n_v - 2)
        wi = fi - i0
        wj = fj - j0
        n = r.size
        rows = np.tile(np.arange(n), 4)
        flat = lambda i, j: i * self.n_v + j  # noqa: E731
        cols = np.concatenate([flat(i0, j0), flat(i0 + 1, j0), flat(i0, j0 + 1), flat(i0 + 1, j0 + 1)])
        weights = np.concatenate([(1 - wi) * (1 - wj), wi * (1 - wj), (1 - wi) * wj, wi * wj])
        matrix = scipy.sparse.csr_matrix((weights, (rows, cols)), shape=(n, self.n_r * self.n_v))
        return matrix, outside

    def interpolate(self, values: np.ndarray, r: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Bilinear values at points (clamped onto the grid)."""
        matrix, _ = self.interpolation_matrix(r, v)
        return (matrix @ np.asarray(values, dtype=float).ravel()).reshape(np.shape(r))

    def cell_oscillation(self, values: np.ndarray) -> np.ndarray:
        """max - min of the four corners of each cell, shape (n_r - 1, n_v - 1).

        Bounds how far a bilinear lookup inside a cell can be from any corner value.
        """
        corners = np.stack([values[:-1, :-1], values[1:, :-1], values[:-1, 1:], values[1:, 1:]])
        return corners.max(axis=0) - corners.min(axis=0)

    def as_dict(self) -> dict:
        return {"r_min": self.r_min, "r_max": self.r_max, "n_r": self.n_r, "v_min": self.v_min, "v_max": self.v_max,
                "n_v": self.n_v}
