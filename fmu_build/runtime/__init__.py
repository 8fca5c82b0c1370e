"""Code that runs inside our FMUs (standard library and the embedded pythonfmu only).

``fmu_build.assemble`` copies these files, with the model, controller and interface
modules they import (``model.params``, ``model.plant``, ``model.interface``,
``controllers.discrete``, ``controllers.interface``), into a package of its own in each
FMU's ``resources/`` and points those imports at the copies. In the source tree the
imports are the project's modules, so every file here imports (with pythonfmu
installed) and linters and IDEs follow it. The model description is written at build
time (``fmu_build.assemble``); the FMUs do not carry its writer.
"""
