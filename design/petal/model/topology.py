"""Hierarchical team topologies: a tree whose leaves are robots (paper §II, "Centroid Based
Topology").

The paper's case is two levels, ``m`` groups of ``n_i`` robots; its introduction asks for deeper
hierarchies ("extending the process"), so any depth is supported as long as every robot sits at
the same depth. A *level* is a depth of internal nodes: the root's shape vectors are the top
level (the paper's inter-group level), the deepest internal nodes' the intra-group level. Levels
are ordered deepest first and the team centroid ``z_c`` comes last, as ``Z`` is (docs/concepts.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .._escape import short_repr
from ..errors import DesignError
from ..limits import MAX_ROBOTS, MAX_TREE_DEPTH


@dataclass(frozen=True)
class Node:
    """A node of the topology tree.

    ``path`` is the tuple of 0-based child indices from the root (``()`` is the root);
    ``first_robot``/``n_robots`` give the contiguous range of robots in its subtree.
    A robot is a node without children.
    """

    path: tuple[int, ...]
    children: tuple[Node, ...]
    first_robot: int
    n_robots: int

    @property
    def is_robot(self) -> bool:
        return not self.children

    @property
    def name(self) -> str:
        """``"root"`` or the 1-based dotted path, e.g. ``"2"`` or ``"1.3"``."""
        return "root" if not self.path else ".".join(str(i + 1) for i in self.path)

    @property
    def n_shape_vectors(self) -> int:
        return max(len(self.children) - 1, 0)


@dataclass(frozen=True)
class Level:
    """One time-scale level: the shape vectors of all nodes at one ``depth``, or the centroid.

    ``offset`` and ``size`` locate its 2-vectors in ``Z`` (in units of 2-vectors);
    ``depth`` is ``None`` for the centroid level.
    """

    name: str
    depth: int | None
    nodes: tuple[Node, ...]
    offset: int
    size: int

    def slice(self) -> slice:
        """The slice of this level's scalar components in the 2n-vector ``Z``."""
        return slice(2 * self.offset, 2 * (self.offset + self.size))


@dataclass(frozen=True)
class Topology:
    """A team: the tree, its robots and its levels (deepest first, centroid last)."""

    root: Node
    levels: tuple[Level, ...]

    @property
    def n_robots(self) -> int:
        return self.root.n_robots

    @property
    def depth(self) -> int:
        """Depth of the robots = number of shape levels (2 for groups of robots)."""
        return len(self.levels) - 1

    @property
    def groups(self) -> tuple[Node, ...]:
        """The deepest internal nodes: the groups whose children are robots."""
        return self.levels[0].nodes

    def internal_nodes(self) -> list[Node]:
        """All internal nodes in depth-first (robot) order."""
        out: list[Node] = []

        def visit(node: Node) -> None:
            if node.is_robot:
                return
            out.append(node)
            for child in node.children:
                visit(child)

        visit(self.root)
        return out

    def group_of_robot(self) -> list[int]:
        """Index of the group (deepest internal node) of every robot, in robot order."""
        out = []
        for g, node in enumerate(self.groups):
            out += [g] * node.n_robots
        return out

    def robot_name(self, i: int) -> str:
        """A human name for robot ``i`` (0-based), e.g. ``"robot 4 (group 2, member 1)"``."""
        for g, node in enumerate(self.groups):
            if node.first_robot <= i < node.first_robot + node.n_robots:
                return f"robot {i + 1} (group {g + 1}, member {i - node.first_robot + 1})"
        raise IndexError(i)


def level_name(depth: int, n_shape_levels: int) -> str:
    """``intra`` for the deepest level, ``inter`` for the root's, ``inter-d<depth>`` between."""
    if depth == n_shape_levels - 1:
        return "intra"
    if depth == 0:
        return "inter"
    return f"inter-d{depth}"


def _check_size(groups: list) -> None:
    """Refuse a tree deeper than MAX_TREE_DEPTH or with more than MAX_ROBOTS robots, before
    any node is built (``[1000000000]`` is refused at once, without a loop over robots)."""
    total, stack = 0, [(groups, 1)]
    while stack:
        spec, depth = stack.pop()
        if depth > MAX_TREE_DEPTH:
            raise DesignError(f"topology.groups: nested more than MAX_TREE_DEPTH = "
                              f"{MAX_TREE_DEPTH} levels deep")
        for item in spec:
            if isinstance(item, list):
                stack.append((item, depth + 1))
            elif isinstance(item, int) and not isinstance(item, bool) and item > 0:
                total += item
                if total > MAX_ROBOTS:
                    raise DesignError(f"topology.groups: more than MAX_ROBOTS = {MAX_ROBOTS} "
                                      "robots")


def build_topology(groups: Any) -> Topology:
    """Build a :class:`Topology` from the design file's ``topology.groups``.

    ``groups`` is a list whose entries are group sizes (robots) or nested lists (subgroups),
    e.g. ``[3, 3, 3]`` or ``[[3, 3], [4, 4, 4]]``.
    """
    if not isinstance(groups, list) or not groups:
        raise DesignError(f"topology.groups: expected a non-empty list of group sizes, "
                          f"got {short_repr(groups)}")
    _check_size(groups)
    counter = [0]

    def make(spec: Any, path: tuple[int, ...]) -> Node:
        where = "topology.groups" + "".join(f"[{i}]" for i in path)
        if isinstance(spec, bool) or not isinstance(spec, int | list):
            raise DesignError(f"{where}: expected a group size or a list, got {short_repr(spec)}")
        first = counter[0]
        if isinstance(spec, int):
            if spec <= 0:
                raise DesignError(f"{where}: a group must have at least one robot, got {spec}")
            kids = []
            for j in range(spec):
                kids.append(Node(path + (j,), (), counter[0], 1))
                counter[0] += 1
            return Node(path, tuple(kids), first, spec)
        if not spec:
            raise DesignError(f"{where}: empty list: a subgroup needs at least one member")
        kids = [make(s, path + (j,)) for j, s in enumerate(spec)]
        return Node(path, tuple(kids), first, counter[0] - first)

    root = make(groups, ())
    depths: set[int] = set()

    def robot_depths(node: Node) -> None:
        if node.is_robot:
            depths.add(len(node.path))
        for c in node.children:
            robot_depths(c)

    robot_depths(root)
    if len(depths) != 1:
        raise DesignError(f"topology.groups: robots sit at different depths {sorted(depths)}; "
                          "every robot must be at the same depth (nest every branch equally)")
    n_levels = depths.pop()

    by_depth: list[list[Node]] = [[] for _ in range(n_levels)]

    def collect(node: Node) -> None:
        if node.is_robot:
            return
        by_depth[len(node.path)].append(node)
        for c in node.children:
            collect(c)

    collect(root)
    levels, offset = [], 0
    for depth in reversed(range(n_levels)):
        nodes = tuple(by_depth[depth])
        size = sum(nd.n_shape_vectors for nd in nodes)
        levels.append(Level(level_name(depth, n_levels), depth, nodes, offset, size))
        offset += size
    levels.append(Level("centroid", None, (root,), offset, 1))
    return Topology(root, tuple(levels))
