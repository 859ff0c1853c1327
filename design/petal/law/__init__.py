"""The sliding-mode law of every level and what it is made of (paper eqs. 6–36).

- :mod:`.sliding_mode` — one level's surface and input, the switching laws: the one
  construction every level shares (eqs. 10–13, 17–20, 24–27)
- :mod:`.derive` — the whole team's law in Z = Φ_M X, the potential's terms (eqs. 33–35), the
  derived CasADi functions (:class:`~.derive.Derivation`)
- :mod:`.barrier`, :mod:`.safety_filter`, :mod:`.filtered_law` — the CBF safety filter: the
  barrier and its numpy reference, the filter as CasADi, the filter between law and torques
- :mod:`.symbolic` — the transformed dynamics P, R in SymPy (``petal derive --latex``)
- :mod:`.analysis` — python-control views: the linearised loop, its eigenvalues per level
"""
