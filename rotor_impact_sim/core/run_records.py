"""What a real-time run is set to do and what it reports: RunSettings, TickCounters, RunReport.

Plain values, no ROS: core.realtime.RealTimeRunner takes RunSettings and gives RunReports; the
simulator node turns them into parameters and diagnostics.
"""

from dataclasses import dataclass, fields
import math

from .excitation import ExcitationProfile
from .parameters import ModelParameters

# The smallest positive real_time_factor and publish_rate: below it a tick's period or span
# (1 / rate, factor / rate) can overflow or round to 0, which the pacing cannot divide by.
SMALLEST_RATE = 1e-6


@dataclass(frozen=True)
class RunSettings:
    """How a run is paced; validated on creation.

    real_time_factor: simulated seconds per clock second, 0 = as fast as possible;
    publish_rate [Hz]: ticks per clock second (per simulated second at factor 0), 0 = none;
    duration [s] of simulated time, 0 = until stopped.
    """

    real_time_factor: float = 1.0
    publish_rate: float = 1000.0
    duration: float = 0.0

    def __post_init__(self) -> None:
        for item in fields(self):
            value = getattr(self, item.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{item.name} must be finite and >= 0, got {value!r}')
        for name in ('real_time_factor', 'publish_rate'):
            value = getattr(self, name)
            if 0.0 < value < SMALLEST_RATE:
                raise ValueError(f'{name} must be 0 or >= {SMALLEST_RATE:g}, got {value!r}')

    @property
    def limit(self) -> float:
        """The simulated time [s] the run ends at (inf without a duration)."""
        return self.duration if self.duration > 0.0 else math.inf


@dataclass(frozen=True)
class TickCounters:
    """Counts of a run (or of the span between two reports)."""

    published: int = 0  # ticks handed over
    skipped: int = 0  # ticks skipped because their deadline had passed
    slips: int = 0  # re-anchorings of the time base because integration fell behind
    slip_time: float = 0.0  # s of clock lost in slips
    integration_wall: float = 0.0  # s of clock spent integrating
    simulated: float = 0.0  # s of simulated time integrated
    impacts: int = 0  # contact onsets

    def minus(self, earlier: 'TickCounters') -> 'TickCounters':
        """Return the counts since `earlier`."""
        return TickCounters(**{item.name: getattr(self, item.name) - getattr(earlier, item.name)
                               for item in fields(self)})


@dataclass(frozen=True)
class RunReport:
    """One snapshot of the runner, with what happened since the previous report.

    Times in s (clock time unless said simulated), clearances in m, omega in rad/s.
    """

    state: str
    reason: str
    sim_time: float
    params: ModelParameters
    excitation: ExcitationProfile
    excitation_frequency: float  # omega in force now
    settings: RunSettings
    total: TickCounters
    period: TickCounters
    period_wall: float  # s of clock since the previous report
    lag: float  # s the last sample came out after its deadline (0 if on time)
    lag_max: float  # largest lag in the period
    lateness_p99: float  # p99 of (hand-over time - deadline) in the period
    casing_min: float  # m, Y over the samples of the period (nan without samples)
    casing_max: float
    latency: dict[str, float]  # command latency statistics (CommandLatency.report)
