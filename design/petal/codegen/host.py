"""The host build of a design: its generated code and the runtime compiled into a shared
library (cached by design key, :mod:`.build_key`, and by content,
:func:`petal.native.compiler.cached_library`) and loaded
(:class:`petal.native.binding.CompiledDesign`, whose ``control`` and ``simulate`` take and
return numpy arrays).
"""

from __future__ import annotations

from pathlib import Path

from ..design import Design
from ..model.plant import Plant, build_plant
from ..native.binding import CompiledDesign
from ..native.compiler import build_and_publish, cached_library, compile_shared, keyed_library
from . import CodegenOptions, generate
from .build_key import design_key
from .controller import GeneratedCode
from .lifted_plant import lifted_for
from .stage import stage_source

HOST_BUILD_KIND = "host-build"
"""The kind recorded in the marker of a ``petal build -o DIR`` folder (see :mod:`petal._io`)."""


def build(design: Design, *, precision: str = "double", plant_robots=None,
          state: str | None = None, out_dir: str | Path | None = None,
          force: bool = False) -> CompiledDesign:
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
    """
    options = CodegenOptions(precision=precision).checked()
    robots = tuple(plant_robots or design.robots)
    state = state or design.simulation.state
    plant = None
    liftable = (out_dir is None and precision == "double" and robots != tuple(design.robots)
                and not design.actuation.velocity)
    if liftable:
        plant = lifted_for(design.robots, state, design.torque_limits, robots)
    plant = plant or build_plant(robots, state, design.torque_limits, design.actuation)
    prefix = options.resolved_prefix(design)
    library = f"lib{prefix}.so"

    def generated() -> tuple[GeneratedCode, dict[str, str], list[str]]:
        """The generated code, the sources the host build adds, the files compiled."""
        code = generate(design, options, plant=plant)
        extra = host_sources(design, plant, code.prefix, precision)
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
        return CompiledDesign(design, plant, precision, folder / library, prefix)
    # a lifted plant's C is the model's lifted graph whatever robots it carries (their
    # constants ride in the state): one key, one library, for every such plant
    lifted = plant.constants != ()
    key = design_key("host", design, precision=precision, state=state, lifted=lifted,
                     robots=tuple(design.robots) if lifted else robots)
    lib = keyed_library(key, compiled)
    return CompiledDesign(design, plant, precision, lib, prefix)


def host_sources(design: Design, plant: Plant, prefix: str, precision: str,
                 fused: bool = True) -> dict[str, str]:
    """The sources a host build adds to the generated code: the fused stage (unless not
    ``fused``) and the host model ``<prefix>_host_model`` that the bindings step
    (:mod:`petal.codegen.stage`)."""
    return {f"{prefix}_stage.c": stage_source(design, plant, prefix, precision, fused)}
