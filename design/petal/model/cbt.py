"""The Centroid Based Transformation Φ_M : X → Z (paper eqs. 3–5; docs/equations.md).

At every internal node with k children of centroids c_1..c_k, k − 1 shape vectors are formed:

* ``"jacobi"`` (normalized, the default): z_l = √(l/(l+1)) · (c_{l+1} − mean(c_1..c_l));
* ``"jacobi-paper"`` (as printed in §IV): z_1 = (c_2 − c_1)/√2, z_l = c_{l+1} − mean(c_1..c_l);
* ``"custom"``: user rows a_l (each summing to zero), z_l = Σ_j a_lj c_j.

A node's centroid is the mean of all robot positions in its subtree (the paper's μ_i, and z_c for
the root), i.e. the children's centroids weighted by their robot counts.

Sign convention: every shape vector is "later minus earlier" (z = (c_2 − c_1)/√2). The paper
prints z_r1 = (μ_1 − μ_2)/√2, the opposite sign; Petal uses (μ_2 − μ_1)/√2 at every level. The
control law is odd in each shape vector, so the sign does not change the torques U.

Φ_M X and Φ_M⁻¹ Z are applied node by node: O(k) per node for the Jacobi forms (running means),
O(k²) for custom rows, hence O(n) for bounded branching, never a dense 2n × 2n product. The
functions work on any 2-vector type supporting ``+``, ``-`` and scalar ``*``: numpy arrays
(last axis 2, any leading batch axes) and CasADi SX/MX columns alike.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from ..errors import DesignError
from .topology import Node, Topology

TRANSFORMS = ("jacobi", "jacobi-paper", "custom")


@dataclass(frozen=True, eq=False)
class NodeTransform:
    """The CBT at one node: ``k − 1`` shape rows over its children plus the centroid weights.

    ``kind`` is ``"jacobi"``, ``"jacobi-paper"`` or ``"custom"``; ``rows`` is the (k−1) × k
    coefficient matrix (for the Jacobi kinds too, for inspection), ``weights`` the children's
    robot counts over the node's, and ``inverse`` the inverse of ``[rows; weights]``. The
    Jacobi kinds are applied by running means and never need the dense ``rows``/``inverse``,
    which are built on first use only, so a group of 10 000 robots costs O(k), not O(k²).
    """

    kind: str
    weights: np.ndarray
    custom_rows: np.ndarray | None = None

    @cached_property
    def rows(self) -> np.ndarray:
        if self.custom_rows is not None:
            return self.custom_rows
        k = len(self.weights)
        rows = np.zeros((k - 1, k))
        for l, a in enumerate(self.jacobi_scale, start=1):
            rows[l - 1, :l] = -a / l
            rows[l - 1, l] = a
        return rows

    @cached_property
    def inverse(self) -> np.ndarray:
        return np.linalg.inv(np.vstack([self.rows, self.weights[None, :]]))

    @property
    def jacobi_scale(self) -> np.ndarray:
        """a_l of z_l = a_l (c_{l+1} − mean(c_1..c_l)), l = 1..k−1 (Jacobi kinds)."""
        k = len(self.weights)
        if self.kind == "jacobi":
            return np.array([math.sqrt(l / (l + 1)) for l in range(1, k)])
        return np.array([1 / math.sqrt(2) if l == 1 else 1.0 for l in range(1, k)])

    def shapes(self, c: Sequence[Any]) -> list[Any]:
        """Shape vectors from the children's centroids ``c``."""
        if self.kind == "custom":
            return [_combine(row, c) for row in self.rows]
        out, running_mean = [], c[0]
        for l, a in enumerate(self.jacobi_scale, start=1):
            out.append(a * (c[l] - running_mean))
            running_mean = running_mean + (c[l] - running_mean) * (1.0 / (l + 1))
        return out

    def centroid(self, c: Sequence[Any]) -> Any:
        return _combine(self.weights, c)

    def children(self, shapes: Sequence[Any], centroid: Any) -> list[Any]:
        """Invert: the children's centroids from this node's shape vectors and centroid."""
        if self.kind == "custom":
            rhs = list(shapes) + [centroid]
            return [_combine(row, rhs) for row in self.inverse]
        # c_l = c_1 + d_l with d_1 = 0, d_{l+1} = mean(d_1..d_l) + z_l / a_l;
        # then c_1 = centroid − Σ w_l d_l.
        d = [0 * centroid]
        running_mean = d[0]
        for l, (a, z) in enumerate(zip(self.jacobi_scale, shapes, strict=True), start=1):
            d.append(running_mean + z * (1.0 / a))
            running_mean = running_mean + (d[l] - running_mean) * (1.0 / (l + 1))
        c1 = centroid - _combine(self.weights, d)
        return [c1 + dl for dl in d]


def _combine(coefficients: np.ndarray, vectors: Sequence[Any]) -> Any:
    """Σ a_j v_j, skipping zero coefficients (keeps symbolic graphs sparse)."""
    acc = None
    for a, v in zip(coefficients, vectors, strict=True):
        a = float(a)
        if a == 0.0:
            continue
        term = v if a == 1.0 else a * v
        acc = term if acc is None else acc + term
    return 0 * vectors[0] if acc is None else acc


def node_transform(node: Node, kind: str, custom_rows: Sequence | None = None) -> NodeTransform:
    """Build and validate the CBT of one internal ``node``."""
    k = len(node.children)
    weights = np.array([c.n_robots / node.n_robots for c in node.children])
    if not (kind == "custom" and custom_rows is not None):
        # the Jacobi forms are invertible by construction (running means, see children())
        return NodeTransform("jacobi" if kind == "custom" else kind, weights)
    rows = _validate_rows(node, custom_rows)
    full = np.vstack([rows, weights[None, :]])
    if np.linalg.matrix_rank(full, tol=1e-10 * max(1.0, np.abs(full).max())) < k:
        raise DesignError(f"topology.custom.{node.name}: the rows are linearly dependent, "
                          "so Φ_M is singular")
    return NodeTransform("custom", weights, rows)


def _validate_rows(node: Node, custom_rows: Sequence) -> np.ndarray:
    k = len(node.children)
    where = f"topology.custom.{node.name}"
    # numpy would read "1" and true as numbers: only TOML numbers are coefficients
    if not (isinstance(custom_rows, list) and all(
            isinstance(row, list) and all(isinstance(a, int | float) and not isinstance(a, bool)
                                          for a in row) for row in custom_rows)):
        raise DesignError(f"{where}: expected a list of {k - 1} rows of {k} numbers")
    try:
        rows = np.array(custom_rows, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise DesignError(f"{where}: expected a list of {k - 1} rows of {k} numbers") from None
    if rows.ndim != 2 or rows.shape != (k - 1, k):
        raise DesignError(f"{where}: expected {k - 1} rows of {k} numbers (one per child), "
                          f"got shape {list(rows.shape)}")
    if not np.all(np.isfinite(rows)):
        raise DesignError(f"{where}: coefficients must be finite")
    for i, row in enumerate(rows):
        if abs(row.sum()) > 1e-9 * max(1.0, np.abs(row).max()):
            raise DesignError(f"{where}: row {i + 1} sums to {row.sum():.6g}, not 0 "
                              "(shape vectors must be translation invariant)")
    return rows


@dataclass(frozen=True, eq=False)
class CBT:
    """Φ_M for a topology: one :class:`NodeTransform` per internal node (paper eq. 5).

    Z is ordered as docs/concepts.md says: levels deepest first, robot order within a level,
    z_c last.
    """

    topology: Topology
    nodes: Mapping[tuple[int, ...], NodeTransform]

    def forward(self, positions: Sequence[Any]) -> list[Any]:
        """Z = Φ_M X as a list of n 2-vectors, from the n robot positions (2-vectors)."""
        shapes: dict[tuple[int, ...], list[Any]] = {}

        def centroid(node: Node) -> Any:
            if node.is_robot:
                return positions[node.first_robot]
            c = [centroid(ch) for ch in node.children]
            tr = self.nodes[node.path]
            shapes[node.path] = tr.shapes(c)
            return tr.centroid(c)

        z_c = centroid(self.topology.root)
        out: list[Any] = []
        for level in self.topology.levels[:-1]:
            for node in level.nodes:
                out += shapes[node.path]
        out.append(z_c)
        return out

    def inverse(self, z: Sequence[Any]) -> list[Any]:
        """X = Φ_M⁻¹ Z as a list of n robot positions, from Z as n 2-vectors."""
        shapes: dict[tuple[int, ...], Sequence[Any]] = {}
        for level in self.topology.levels[:-1]:
            pos = level.offset
            for node in level.nodes:
                shapes[node.path] = z[pos:pos + node.n_shape_vectors]
                pos += node.n_shape_vectors
        positions: list[Any] = [None] * self.topology.n_robots

        def descend(node: Node, centroid: Any) -> None:
            if node.is_robot:
                positions[node.first_robot] = centroid
                return
            kids = self.nodes[node.path].children(shapes[node.path], centroid)
            for ch, c in zip(node.children, kids, strict=True):
                descend(ch, c)

        descend(self.topology.root, z[-1])
        return positions

    def coefficients(self) -> np.ndarray:
        """The n × n coefficient matrix Φ (Φ_M = Φ ⊗ I₂), built from the node transforms."""
        n = self.topology.n_robots
        return np.array(self.forward(list(np.eye(n))))

    def inverse_coefficients(self) -> np.ndarray:
        """The n × n coefficient matrix of Φ_M⁻¹ (applied to Z's 2-vectors)."""
        n = self.topology.n_robots
        return np.array(self.inverse(list(np.eye(n))))

    def inverse_abs_row_sums(self, start: int, stop: int, block: int = 256) -> np.ndarray:
        """Σ_{k ∈ [start, stop)} |(Φ⁻¹)_jk| for every robot j (n,): the inverse applied to
        unit vectors ``block`` columns at a time, so the n × n inverse is never held (O(n ·
        block) memory: a 10,000-robot team's dense Φ⁻¹ would be 800 MB)."""
        n = self.topology.n_robots
        sums = np.zeros(n)
        for first in range(start, stop, block):
            width = min(stop, first + block) - first
            unit = np.zeros((n, width))
            unit[np.arange(first, first + width), np.arange(width)] = 1.0
            sums += np.abs(np.array(self.inverse(list(unit)))).sum(axis=1)
        return sums

    def matrix(self) -> np.ndarray:
        """The dense 2n × 2n Φ_M, for inspection only (O(n²) memory)."""
        return np.kron(self.coefficients(), np.eye(2))

    def condition_number(self) -> float:
        """cond₂(Φ_M) = cond₂(Φ), from the dense coefficients (inspection)."""
        return float(np.linalg.cond(self.coefficients()))

    # Numeric convenience on stacked vectors (last axis 2n), e.g. X or a trajectory of X.
    def apply(self, x: np.ndarray) -> np.ndarray:
        """Φ_M x for x of shape (..., 2n)."""
        return _stacked(self.forward, x)

    def apply_inverse(self, z: np.ndarray) -> np.ndarray:
        """Φ_M⁻¹ z for z of shape (..., 2n)."""
        return _stacked(self.inverse, z)


def _stacked(fn: Callable[[list], list], x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    n = x.shape[-1] // 2
    blocks = [x[..., 2 * i:2 * i + 2] for i in range(n)]
    return np.concatenate(fn(blocks), axis=-1)


def build_cbt(topology: Topology, kind: str = "jacobi",
              custom: Mapping[str, Sequence] | None = None) -> CBT:
    """Build Φ_M for ``topology``.

    ``kind`` is one of :data:`TRANSFORMS`. With ``"custom"``, ``custom`` maps node names
    (``"root"``, ``"1"``, ``"1.2"``, …) to coefficient rows; unlisted nodes use ``"jacobi"``.
    """
    if kind not in TRANSFORMS:
        raise DesignError(f"topology.transform: {kind!r} is not one of {', '.join(TRANSFORMS)}")
    custom = dict(custom or {})
    if custom and kind != "custom":
        raise DesignError("topology.custom: given, but topology.transform is not \"custom\"")
    nodes = {}
    for node in topology.internal_nodes():
        rows = custom.pop(node.name, None)
        nodes[node.path] = node_transform(node, kind, rows)
    if custom:
        name = sorted(custom)[0]
        raise DesignError(f"topology.custom.{name}: no such group node (use \"root\", \"1\", "
                          "\"1.2\", … with 1-based indices)")
    return CBT(topology, nodes)
