"""FMI 2.0 co-simulation FMUs of the EHA plant and its controllers, built with pythonfmu.

Thin adapters, no physics: ``runtime/`` holds the slaves that run inside the FMUs
(standard library only) around copies of ``model/params.py``, ``model/plant.py`` and
``controllers/discrete.py``.

- ``fmu_build.builtin.fmu_path(name)``: "EHA", "QFT_N", "QFT_FTC" -> a built, cached .fmu
- ``fmu_build.assemble``: staging and building one FMU (unique package/module names)
- ``fmu_build.design_file``: the controller TOML format (``python -m fmu_build controller``)
- ``fmu_build.osp``: ``OspSystemStructure.xml`` of the closed loop for OSP libcosim
- ``fmu_build.crosscheck``: the FMI cross-check layout
- ``fmu_build.env``: what non-Python hosts need (``python -m fmu_build env``)
"""
