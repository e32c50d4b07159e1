"""Example plugins of the Eely OSF suite (SPEC 14), installed with pip like any other.

- :class:`~eely_example_plugins.laws.BoundaryLayerSmc` (``blsmc``): sliding mode on an
  integral sliding surface with a boundary layer (Slotine and Li 1991), in plain numpy.
- :class:`~eely_example_plugins.tasks.JointLimitTask` (``joint_limit``): one joint's angle,
  kept inside its limits as a set-based inequality task.
- ``scenarios/III-joint-limits.yaml``: scenario III with every joint kept inside +-90 deg.
"""

from importlib import resources
from pathlib import Path


def scenario_path(name: str = "III-joint-limits") -> Path:
    """The path of one of the package's scenario files."""
    return Path(str(resources.files("eely_example_plugins") / "scenarios" / f"{name}.yaml"))
