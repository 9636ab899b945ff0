"""The ROS-free core: parameters, compiled model and integrator, analysis helpers.

The names below are loaded when first used: the compiled model's modules take most of a second
to import, and the bag tools, the recorder and replay read files with core.config and quote
values with core.text without ever simulating.
"""

import importlib

_MODULE_OF = {'ModelParameters': 'parameters', 'PARAMETER_SPECS': 'parameters',
              'ParameterError': 'parameters', 'IntegrationFailed': 'simulation',
              'peak_to_peak': 'simulation', 'simulate': 'simulation',
              'Simulation': 'simulation', 'SimulationDiverged': 'simulation',
              'Trajectory': 'simulation'}

__all__ = list(_MODULE_OF)


def __getattr__(name):
    if name not in _MODULE_OF:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    return getattr(importlib.import_module(f'.{_MODULE_OF[name]}', __name__), name)


def __dir__():
    return sorted(set(globals()) | set(__all__))
