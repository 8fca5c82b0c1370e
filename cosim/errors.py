"""The error of a malformed scenario, shared by the scenario loader and the system-file
reader (``cosim.systems``), which does not import the loader."""

__all__ = ["ScenarioError"]


class ScenarioError(ValueError):
    """A malformed scenario; str(err) is the one-line message."""
