"""The ROS-free foundation: the model, its integrator, simulation, real-time pacing, scheduling.

Also what every program shares: config files, bounded text, exit codes, child processes.
May import: the standard library, numpy, scipy, numba, PyYAML. Must not import: rclpy, or any
other folder of this package.

The names below load on first use (PEP 562): the compiled model's modules take most of a
second to import, and a process that needs only a light module of the core
(core.scheduling, core.config, core.text) never simulates.
"""


import importlib
from typing import Any, TYPE_CHECKING

if TYPE_CHECKING:  # the same names, for a type checker, which cannot follow __getattr__
    from .parameters import ModelParameters, PARAMETER_SPECS, ParameterError  # noqa: F401
    from .simulation import (IntegrationFailed, peak_to_peak, simulate,  # noqa: F401
                             Simulation, SimulationDiverged, Trajectory)

_EXPORTS = {'ModelParameters': 'parameters', 'PARAMETER_SPECS': 'parameters',
            'ParameterError': 'parameters', 'IntegrationFailed': 'simulation',
            'peak_to_peak': 'simulation', 'simulate': 'simulation', 'Simulation': 'simulation',
            'SimulationDiverged': 'simulation', 'Trajectory': 'simulation'}

__all__ = list(_EXPORTS)


def __getattr__(name: str) -> Any:
    """Load an exported name from its module on first use."""
    if name not in _EXPORTS:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    value = getattr(importlib.import_module(f'.{_EXPORTS[name]}', __name__), name)
    globals()[name] = value
    return value
