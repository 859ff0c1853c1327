"""The C runtime seen from Python, and the compiler: nothing here knows CasADi or how a design
becomes C.

- :mod:`.abi` — every return code, structure, layout and size of ``runtime/petal.h`` and
  ``runtime/petal_measure.h``, mirrored once (a test compares them with the headers)
- :mod:`.runtime_files` — where the runtime's sources are (the package, or the checkout)
- :mod:`.compiler` — compiling host libraries (through the build cache) and publishing what a
  build made into an output folder
- :mod:`.binding` — a loaded host library: the controller and the closed loops on numpy arrays
- :mod:`.measuring` — the measuring loop of a library (one run, or four on lanes)
"""
