"""The robots and the team as mathematics, no law and no I/O: the robot of eq. (1)
(:mod:`.robot`), the tree of groups (:mod:`.topology`) and its transform Φ_M (:mod:`.cbt`,
eqs. 3–5), the same robot derived from its Lagrangian (:mod:`.lagrangian`, its SymPy trees kept
by :mod:`.sympy_store`), the simulated plant (:mod:`.plant`) and the pair potential of
section III (:mod:`.potential`).
"""
