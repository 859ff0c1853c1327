"""C99 of the CBF safety filter and of its uniform-grid neighbour search.

Both are ``static`` functions named with a prefix, for the generated controller file: heap-free
(no malloc; work arrays on the stack sized by the compile-time team size N, a k-nearest
filter's per-robot rows by min(k, N − 1) plus the walls), reentrant (no
mutable statics; the radii table is ``static const``), float-clean (a float build uses float
constants ``0.5f`` and ``sqrtf``-style calls only, so it passes ``-Wdouble-promotion``).

* :func:`grid_c_source`: ``<prefix>_grid`` (a hashed uniform grid, table size a power of two
  ≥ 2N) with ``<prefix>_grid_build``, ``<prefix>_grid_radius`` (neighbours within a radius)
  and ``<prefix>_grid_nearest`` (k nearest by (distance, index)); both queries return ascending
  indices and equal a brute force exactly. The collision-avoidance potential's pair loop with
  a cut-off uses it too (:mod:`.potential_c`), so it is emitted separately (once per file and
  prefix). :func:`petal.codegen.c_printer.literal` writes the constants of both.
* :func:`cbf_c_source`: ``int <prefix>_cbf_filter(X, Xdot, a_nom, a, diag)``, the filter of
  :mod:`petal.law.barrier` with the spec compiled in (its exact per-robot solve is
  ``templates/cbf_solve.c.in``); emit it after the grid.
* :func:`velocity_cbf_c_source`: ``int <prefix>_vcbf_filter(X, u_nom, u, diag)``, the velocity
  filter of :mod:`petal.law.velocity_barrier`; the same grid, the same Hildreth sweeps
  (``templates/hildreth.c.in``), the same wall table.

The templates are ``templates/grid.c.in`` and ``templates/cbf.c.in`` (:mod:`.templating`).
"""

from __future__ import annotations

import re
from string import Template

from ..errors import DesignError
from ..law.barrier import COLLISION_MARGIN, SafetySpec
from ..law.velocity_barrier import constants as velocity_constants
from .c_printer import literal
from .options import PRECISIONS
from .templating import render

_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,62}\Z")
_MATH = ("sqrt", "fmax", "fmin", "fabs", "floor")
CELL_SLACK = 1.01      # radius grids: cells this much wider than the radius
REACH_SLACK = 0.005    # cells of rounding slack in a radius query's reach
RING_SLACK = 0.25      # cells of rounding slack in the k-nearest stopping bound


def _check(prefix: str, precision: str, n: int) -> None:
    if not isinstance(prefix, str) or not _IDENTIFIER.match(prefix):
        raise DesignError(f"safety: C prefix {prefix!r} is not an identifier "
                          "([A-Za-z_][A-Za-z0-9_]*, at most 63 characters)")
    if precision not in PRECISIONS:
        raise DesignError(f"safety: precision {precision!r} is not double or float")
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise DesignError(f"safety: team size n must be an int ≥ 1, got {n!r}")


def _common(prefix: str, precision: str, n: int) -> dict[str, str]:
    suffix = "f" if precision == "float" else ""
    values = {"prefix": prefix, "real": precision, "N": str(n),
              "zero": literal(0.0, precision), "one": literal(1.0, precision)}
    values.update({name: name + suffix for name in _MATH})
    return values


def grid_table_size(n: int) -> int:
    """The grid's bucket count: the smallest power of two ≥ 2n."""
    return 1 << max(1, (2 * n - 1).bit_length())


def grid_c_source(prefix: str, precision: str, n: int) -> str:
    """The grid type and its build / radius / k-nearest functions for n robots (C99)."""
    _check(prefix, precision, n)
    values = _common(prefix, precision, n)
    values.update(table=str(grid_table_size(n)),
                  max_cell=literal(4096.0, precision), half=literal(0.5, precision),
                  cell_slack=literal(CELL_SLACK, precision),
                  reach_slack=literal(REACH_SLACK, precision),
                  ring_slack=literal(RING_SLACK, precision))
    return render("grid.c.in", values)


def _wall_values(values: dict[str, str], spec: SafetySpec, n: int,
                 fragment: str) -> dict[str, str]:
    """The template's wall placeholders: without a boundary the filter's C is the same text as
    before walls existed; with one, a per-robot table of the shifted walls and the four rows
    of ``templates/<fragment>`` after the pair rows."""
    rows, count = values["neighbor_rows"], values["stack_neighbors"]
    if spec.boundary is None:
        return {"rows": rows, "stack_rows": count, "total": "m", "wall_rows": ""}
    precision, prefix = values["real"], values["prefix"]
    limits = ",\n    ".join("{" + ", ".join(literal(v, precision) for v in spec.wall_limits(i))
                            + "}" for i in range(n))
    table = (f"/* x_min + r_i, x_max - r_i, y_min + r_i, y_max - r_i per robot [m] */\n"
             f"static const {precision} {prefix}_cbf_walls[{n}][4] = {{\n    {limits}}};\n")
    return {"rows": str(int(rows) + 4), "stack_rows": f"({count} + 4)", "total": "(m + 4)",
            "wall_rows": render(fragment, values).rstrip("\n"),
            "radii_table": values["radii_table"] + table}


def _filter_values(prefix: str, precision: str, spec: SafetySpec, n: int,
                   constants: dict[str, float], unit: str) -> dict[str, str]:
    """The placeholders both filter templates share: types, the constants as literals, the
    pair distance, the neighbour query, the sweep count."""
    _check(prefix, precision, n)
    if n != spec.n_robots:
        raise DesignError(f"safety: the spec has {spec.n_robots} radii but n = {n}")
    values = _common(prefix, precision, n)
    values.update({key: literal(value, precision) for key, value in constants.items()})
    if spec.distance is None:
        radii = ", ".join(literal(r, precision) for r in spec.radii)
        values["radii_table"] = (f"static const {precision} {prefix}_cbf_radii[{n}] = "
                                 f"{{{radii}}};\n")
        values["pair_distance"] = (f"({prefix}_cbf_radii[i] + {prefix}_cbf_radii[j] + "
                                   f"{literal(COLLISION_MARGIN, precision)})")
    else:
        values["radii_table"] = ""
        values["pair_distance"] = literal(spec.distance, precision)
    prefix = values["prefix"]
    if spec.by_radius:      # any number of robots can be within the radius: rows for N
        values.update(neighbors=f"Neighbours: every robot within {spec.neighbors!r} m",
                      build_radius=literal(float(spec.neighbors), precision), build_k="0",
                      neighbor_rows=str(n), stack_neighbors="N", near_scratch="",
                      query=f"{prefix}_grid_radius(&grid, X, i, {values['radius2']}, nb)")
    else:                   # min(k, N - 1) neighbours: rows for them only (at least 2:
        # gcc turns a one-element array into a scalar and then no longer sees that the row
        # loops, bounded by m, read only rows they wrote: -Wmaybe-uninitialized)
        rows = max(2, min(spec.neighbors, n - 1))
        values.update(neighbors=f"Neighbours: the {spec.neighbors} nearest (ties by index)",
                      build_radius=values["zero"], build_k=str(spec.neighbors),
                      neighbor_rows=str(rows), stack_neighbors="min(k, N - 1)",
                      near_scratch=f"    {precision} near[{rows}];   /* the query's scratch */\n",
                      query=f"{prefix}_grid_nearest(&grid, X, i, {spec.neighbors}, nb, near)")
    values.update(iterations=str(spec.iterations),
                  deadlock="1" if spec.deadlock_resolution else "0",
                  tolerance_text=f"{spec.residual_tolerance!r} {unit}")
    return values


def cbf_c_source(prefix: str, precision: str, spec: SafetySpec, n: int) -> str:
    """``static int <prefix>_cbf_filter(...)`` for the spec, n robots (C99); needs
    :func:`grid_c_source` with the same prefix and n emitted before it."""
    values = _filter_values(prefix, precision, spec, n, spec.constants(), "m/s^2")
    values.update(neg_half=literal(-0.5, precision),
                  huge="HUGE_VALF" if precision == "float" else "HUGE_VAL")
    values["class_k"] = Template(
        "$gamma * (h * h * h)" if not spec.sampled else
        "$fmin($gamma * ((h - $margin) * (h - $margin) * (h - $margin)), $rate * (h - $margin))"
    ).substitute(values)   # the template's own $-substitution, on the one expression
    values.update(_wall_values(values, spec, n, "cbf_walls.c.in"))
    values["solve"] = render("cbf_solve.c.in", values).rstrip("\n")
    return render("cbf.c.in", values)


def velocity_cbf_c_source(prefix: str, precision: str, spec: SafetySpec, n: int) -> str:
    """``static int <prefix>_vcbf_filter(X, u_nom, u, diag)``, the velocity filter of
    :mod:`petal.law.velocity_barrier` for the spec, n robots (C99); needs
    :func:`grid_c_source` with the same prefix and n emitted before it."""
    values = _filter_values(prefix, precision, spec, n, velocity_constants(spec), "m/s")
    if spec.slots is None:
        values["pair_side"] = values["zero"]
    else:
        slots = ",\n    ".join("{" + ", ".join(literal(v, precision) for v in slot) + "}"
                              for slot in spec.slots)
        values["radii_table"] += (f"/* the formation's slots xi_i [m]: the pair turn's side */\n"
                                  f"static const {precision} {prefix}_vcbf_slots[{n}][2] = {{\n"
                                  f"    {slots}}};\n")
        values["pair_side"] = (f"(gx[k] * ({prefix}_vcbf_slots[i][1] - {prefix}_vcbf_slots[j][1])"
                               f" - gy[k] * ({prefix}_vcbf_slots[i][0] - "
                               f"{prefix}_vcbf_slots[j][0]))")
    values.update(_wall_values(values, spec, n, "vcbf_walls.c.in"))
    values["after_sweeps"] = render("vcbf_shrink.c.in", values).rstrip("\n")
    values["hildreth"] = render("hildreth.c.in", values).rstrip("\n")
    return render("vcbf.c.in", values)
