"""What the controller node runs, ROS-free: estimation, schedule, adaptation, refinement.

The controller node (nodes/controller.py) and the offline scenarios (studies/control/) both drive
control.controller.ClearanceController. May import: core/. Must not import: rclpy, or any folder
but core/.
"""


from .command_shaper import CommandShaper
from .controller import ClearanceController
from .extremum import ExtremumSeeker
from .schedule import ClearanceSchedule, ScheduleError
from .settings import ControllerSettings, MODES, SETTINGS
from .signals import FrequencyEstimator, SlidingPeakToPeak
from .watchdog import Watchdog

__all__ = ['ClearanceController', 'ClearanceSchedule', 'CommandShaper', 'ControllerSettings',
           'ExtremumSeeker', 'FrequencyEstimator', 'MODES', 'ScheduleError', 'SETTINGS',
           'SlidingPeakToPeak', 'Watchdog']
