"""Code that runs inside our FMUs (standard library and the embedded pythonfmu only).

``fmu_build.assemble`` copies these files, with ``model/params.py``, ``model/plant.py``
and ``controllers/discrete.py``, into a package of its own in each FMU's
``resources/``; ``plant_slave`` and ``controller_slave`` import their physics
relatively from there, so only ``fmi_base`` is importable from the host.
"""
