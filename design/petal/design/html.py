"""A design as a notebook shows it: its levels and gains as an HTML table (text escaped)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._escape import html_text

if TYPE_CHECKING:
    from .spec import Design


def design_html(design: Design) -> str:
    """``Design._repr_html_``: team, switching, trajectory, potential and a row per level."""
    topo = design.topology
    rows = "".join(
        f"<tr><td>{lv.name}</td><td>{2 * lv.size}</td><td>{g.lam:.4g}</td>"
        f"<td>{g.delta:.4g}</td><td>{g.epsilon:.4g}</td><td>{g.reaching_rate:.4g}</td>"
        f"<td>{'yes' if design.potential and lv.name in design.potential.levels else ''}</td>"
        "</tr>" for lv, g in zip(topo.levels, design.level_gains(), strict=True))
    pot = ("off" if design.potential is None else
           f"b = {design.potential.b:g}, c = {design.potential.c:g}, {design.potential.mode}"
           + (f", cut-off {design.potential.cutoff:g} m" if design.potential.cutoff else ""))
    traj = ", ".join(e.text for e in design.trajectory)
    return (f"<b>Design {html_text(design.name)}</b>: {design.n_robots} robots in "
            f"{len(topo.groups)} groups (sizes {[g.n_robots for g in topo.groups]}), "
            f"{len(topo.levels)} levels; switching {design.gains.switching}; "
            f"z<sub>cd</sub>(t) = ({html_text(traj)}); potential {pot}"
            + (f"<br><i>{html_text(design.description)}</i>" if design.description else "")
            + "<table><tr><th>level</th><th>size of Z<sub>k</sub></th><th>λ</th>"
            "<th>δ</th><th>ε</th><th>K = δ/ε</th><th>potential</th></tr>"
            f"{rows}</table>")
