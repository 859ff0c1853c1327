"""A physics engine as the independent plant (docs/crosscheck.md): MuJoCo, with wheel contact
and friction, runs the design's compiled controller, so that what Petal's own plant cannot show
(wheels that slip when the law asks for more than the floor gives, casters, contact) shows.

- :mod:`.mjcf` — the team's MJCF from the design alone (ElementTree; needs no MuJoCo)
- :mod:`.loop` — the closed loop on the engine (``verify.plant = "mujoco"``)
- :mod:`.agreement` — ``petal crosscheck``: the engine against Petal's Lagrangian plant
- :mod:`.friction` — ``petal envelope --friction``: the least μ at which verify passes
- :mod:`.dependency` — MuJoCo itself, the optional extra ``petal[mujoco]``

MuJoCo is imported inside the functions that run it, never when Petal is imported.
"""
