"""Physics of the single-rod EHA: parameters (``model.params``), the nonlinear plant
(``model.plant``, standard library only) and the linear plants (``model.linear``).

Nothing here knows about FMI. Import the submodules directly; this package imports
none of them so that the FMU runtime can carry ``params`` and ``plant`` alone.
"""
