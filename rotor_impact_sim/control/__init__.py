"""Active clearance control, ROS-free: estimation, schedule, extremum seeking, actuator model.

The controller node (rotor_impact_sim.nodes.controller) and the offline scenario runner
(control.scenario, `analyze control`) both drive control.controller.ClearanceController.
"""

from .controller import (ClearanceController, CommandShaper, ControllerSettings, MODES,
                         SETTINGS, Watchdog)
from .extremum import ExtremumSeeker
from .schedule import ClearanceSchedule, ScheduleError
from .signals import FrequencyEstimator, SlidingPeakToPeak

__all__ = ['ClearanceController', 'ClearanceSchedule', 'CommandShaper', 'ControllerSettings',
           'ExtremumSeeker', 'FrequencyEstimator', 'MODES', 'ScheduleError', 'SETTINGS',
           'SlidingPeakToPeak', 'Watchdog']
