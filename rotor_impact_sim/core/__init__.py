"""The ROS-free core: parameters, compiled model and integrator, analysis helpers."""

from .parameters import ModelParameters, PARAMETER_SPECS, ParameterError
from .simulation import (IntegrationFailed, peak_to_peak, simulate, Simulation,
                         SimulationDiverged, Trajectory)

__all__ = ['ModelParameters', 'PARAMETER_SPECS', 'ParameterError', 'IntegrationFailed',
           'peak_to_peak', 'simulate', 'Simulation', 'SimulationDiverged', 'Trajectory']
