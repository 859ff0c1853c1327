"""The host build of a design: its generated code and the runtime compiled into a shared
library (cached by design key, :mod:`.build_key`, and by content,
:func:`petal.native.compiler.cached_library`) and loaded
(:class:`petal.native.binding.CompiledDesign`, whose ``control`` and ``simulate`` take and
return numpy arrays). The code is the straight line with its fused stage (:mod:`.stage`) for
small teams and the structured form (:mod:`.structured_c`) from :data:`HOST_STRUCTURED_FROM`
robots on, where it carries the design (:func:`host_form`).
"""

from __future__ import annotations

from pathlib import Path

from ..design import Design
from ..errors import DesignError
from ..model.plant import Plant, build_plant
from ..native.binding import CompiledDesign
from ..native.compiler import build_and_publish, cached_library, compile_shared, keyed_library
from . import CodegenOptions, generate
from .build_key import design_key
from .controller import GeneratedCode
from .lifted_plant import lifted_for
from .stage import stage_source
from .structured_c import carries

HOST_FORMS = ("straight", "structured")
"""The forms of a host build's controller and plant (:func:`host_form`): the straight line with
the fused one-graph stage (:mod:`.stage`), or the structured form (:mod:`.structured_c`) whose
host model has no stage (the stepper calls control, plant output and plant rhs)."""

HOST_STRUCTURED_FROM = 30
"""Robots from which a host build (:func:`build`: ``petal simulate``, ``petal build``,
``verify``, sweeps) uses the structured form, for a design and plant it carries.

Measured (``scripts/large_team_benchmark.py --host-threshold [--potential]``, flat groups of
10, gcc -O2, a cold build into a fresh build cache in wall seconds, the RK4 step in thread CPU
time, the design's default run of 200,000 steps), straight / structured:

* no potential: cold build 1.04 / 0.46 s at 10 robots, 2.13 / 0.22 s at 20, 2.24 / 0.34 s at
  30, 6.73 / 0.42 s at 50, 18.3 / 0.59 s at 100 (the fused stage's compile grows faster than
  n); the step 0.65×, 0.84×, 0.76×, 0.64×, 0.74× the
  structured one's (the fused stage evaluates sin θ, cos θ once); build + default run 1.30×,
  2.21×, 1.63×, 2.12×, 3.20× the structured one's;
* with a potential (b = 1, c = 0.5, cutoff 2 m; the fused stage holds all n(n−1)/2 pairs):
  cold build 2.85 / 0.76 s at 10, 13.6 / 0.68 s at 20, 52.3 / 1.36 s at 30, over 14 minutes
  (stopped, 2.8 GB) / — at 50; the step 1.11×, 2.91×, 4.03× the structured one's;
  build + default run 2.14×, 7.18×, 14.1×.

From 30 robots on the structured build and run is the faster one cold, with or without a
potential, and the straight compile is no longer a couple of seconds. Below, without a
potential a cached straight library (a sweep's, a verify's repeated runs) steps up to 1.6×
faster; with one the structured form is the faster already at 10–20 robots, but one threshold
keeps every preset (at most 22 robots) on the straight line, bit for bit the CasADi
backend's."""

HOST_BUILD_KIND = "host-build"
"""The kind recorded in the marker of a ``petal build -o DIR`` folder (see :mod:`petal._io`)."""


def build(design: Design, *, precision: str = "double", plant_robots=None,
          state: str | None = None, out_dir: str | Path | None = None,
          force: bool = False, form: str | None = None) -> CompiledDesign:
    """Generate, compile (cached) and load the controller and plant of ``design``.

    A cached build is looked up by its design key first (:mod:`.build_key`): a library built
    before from the same design, Petal and inputs is loaded without deriving the law or
    generating its C; the plant is built all the same (the loaded design steps it).

    With ``out_dir`` the sources and the library are built in a private temporary folder and
    published into ``out_dir`` only when the build succeeded (a failed build leaves nothing);
    a non-empty ``out_dir`` that is not a previous host build is refused unless ``force``.

    A cached double build of a plant other than the design's model compiles the model's
    lifted plant (:mod:`petal.codegen.lifted_plant`: the plant's constants are runtime inputs
    carried in the state, the same bits as that plant compiled on its own), so that every such plant
    (uncertainty seeds, a ``plant.*`` sweep of sampled-data runs) shares one library.

    ``form`` (``"straight"`` or ``"structured"``) forces the form of the controller and plant
    C; by default :func:`host_form` picks it (the structured form from
    :data:`HOST_STRUCTURED_FROM` robots on, where it carries the design and plant). The form
    is part of the design key: the two never share a cache entry.
    """
    if form is not None and form not in HOST_FORMS:
        raise DesignError(f"form: {form!r} is not straight or structured")
    robots = tuple(plant_robots or design.robots)
    state = state or design.simulation.state
    plant = None
    liftable = (out_dir is None and precision == "double" and robots != tuple(design.robots)
                and not design.actuation.velocity)
    if liftable:
        plant = lifted_for(design.robots, state, design.torque_limits, robots)
    plant = plant or build_plant(robots, state, design.torque_limits, design.actuation)
    form = form or host_form(design, plant)
    options = CodegenOptions(precision=precision, form=form).checked()
    prefix = options.resolved_prefix(design)
    library = f"lib{prefix}.so"

    def generated() -> tuple[GeneratedCode, dict[str, str], list[str]]:
        """The generated code, the sources the host build adds, the files compiled."""
        code = generate(design, options, plant=plant)
        extra = host_sources(design, plant, code.prefix, precision,
                             fused=form == "straight")
        return code, extra, [f"{code.prefix}.c", f"{code.prefix}_model.c", *extra,
                             *(name for name in code.files if name.endswith("_differentiator.c"))]

    def compiled() -> Path:
        code, extra, names = generated()
        return cached_library(code.files, extra, names, library, precision)

    if out_dir is not None:   # the generated folder, the stage and the library, published
        def compile_into(tmp: Path) -> None:
            code, extra, names = generated()
            compile_shared({**code.folder(), **extra}, names, library, precision, tmp)

        folder = build_and_publish(out_dir, HOST_BUILD_KIND, compile_into, force=force)
        return CompiledDesign(design, plant, precision, folder / library, prefix, form)
    # a lifted plant's C is the model's lifted graph whatever robots it carries (their
    # constants ride in the state): one key, one library, for every such plant
    lifted = plant.constants != ()
    key = design_key("host", design, precision=precision, state=state, lifted=lifted,
                     robots=tuple(design.robots) if lifted else robots, form=form)
    lib = keyed_library(key, compiled)
    return CompiledDesign(design, plant, precision, lib, prefix, form)


def host_form(design: Design, plant: Plant) -> str:
    """The form of a host build of ``design`` on ``plant``: ``"structured"`` from
    :data:`HOST_STRUCTURED_FROM` robots on when :func:`.structured_c.carries` the design and
    plant (not a lifted plant, nor one whose robots differ from the design's, nor what
    ``--form structured`` refuses), else ``"straight"`` (as ``--form auto`` falls back)."""
    if design.n_robots >= HOST_STRUCTURED_FROM and carries(design, plant):
        return "structured"
    return "straight"


def host_sources(design: Design, plant: Plant, prefix: str, precision: str,
                 fused: bool = True) -> dict[str, str]:
    """The sources a host build adds to the generated code: the fused stage (unless not
    ``fused``) and the host model ``<prefix>_host_model`` that the bindings step
    (:mod:`petal.codegen.stage`)."""
    return {f"{prefix}_stage.c": stage_source(design, plant, prefix, precision, fused)}
