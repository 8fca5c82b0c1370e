"""FMI 2.0 co-simulation FMUs of the EHA plant and its controllers, in two backends:
pythonfmu (the default) and native C.

Thin adapters, no physics: ``runtime/`` holds the pythonfmu slaves that run inside the
FMUs (standard library only) around copies of ``model/params.py``, ``model/plant.py``,
``model/interface.py``, ``controllers/discrete.py`` and ``controllers/interface.py``;
``native/`` holds the C ports of the same code.

- ``fmu_build.builtin.fmu_path(name, backend=...)``: "EHA", "QFT_N", "QFT_FTC" -> a built,
  cached .fmu (``BACKENDS = ("python", "native")``)
- ``fmu_build.assemble``: staging and building one pythonfmu FMU (unique package/module names)
- ``fmu_build.native``: the native C backend (``build``, ``build_builtin``; a sanitizer
  variant for memory-safety runs), with ``native.generate`` (model description and
  ``model_data.h``) and ``native.builder`` (compile, zip)
- ``fmu_build.model_description``: the one modelDescription.xml writer both backends use
- ``fmu_build.interfaces``: the built-in FMUs' interface tables by name, the README's variable list
- ``fmu_build.design_file``: the controller TOML format (``python -m fmu_build controller``)
- ``fmu_build.table``: signal table FMUs (signals as a source FMU, pythonfmu or native C, for SSP export)
- ``fmu_build.osp``: ``OspSystemStructure.xml`` of the closed loop for OSP libcosim
- ``fmu_build.crosscheck``: the FMI cross-check layout
- ``fmu_build.env``: what non-Python hosts need (``python -m fmu_build env``)
- ``fmu_build.guard``: refuses FMU builds and C compilers under ``EHA_NO_FMU_BUILD`` (the unit test tier)
"""
