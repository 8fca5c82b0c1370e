"""The error of a malformed scenario, shared by the scenario loader and the system-file
reader (``cosim.systems``), which does not import the loader."""

__all__ = ["ScenarioError"]


class ScenarioError(ValueError):
    """A malformed scenario; str(err) is the one-line message."""


# Its public home is cosim.scenario (which imports it): tracebacks, reprs and pickles
# name it there, as numpy's set_module does for its public names.
ScenarioError.__module__ = "cosim.scenario"
