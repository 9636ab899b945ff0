"""The excitation frequency over time: the kinds of profile omega(t), checked and made concrete.

A profile is given by a kind, breakpoint times [s] counted from the moment the profile takes
effect, and frequencies [rad/s]:

- constant: omega = the constant frequency (the lists are not used);
- ramp: times [t_a, t_b] (t_b > t_a), frequencies [omega_a, omega_b]: omega_a until t_a,
  linear to omega_b at t_b, then held;
- step: times [t_1 < ... < t_n], frequencies [omega_0, omega_1, ..., omega_n]: omega jumps from
  omega_{k-1} to omega_k at t_k (a staircase);
- points: equally long lists of (time, omega); linear in between, held before the first and
  after the last point; two equal consecutive times make a step.

The phase theta = integral of omega dt stays continuous through every change (the model's
piecewise-linear profile arrays carry it).
"""

from dataclasses import dataclass
import math
from typing import Iterable

from .model import constant_profile, piecewise_linear_profile, Profile
from .parameters import PARAMETER_SPECS
from .text import excerpt, list_text

PROFILE_KINDS = ('constant', 'ramp', 'step', 'points')
MAX_PROFILE_POINTS = 10000
# s: the latest breakpoint, as the simulator's longest duration. Much later ones make the
# phase omega x t overflow (1e308 s) or lose its precision.
MAX_PROFILE_TIME = 1e9


def excitation_breakpoints(kind: str, times: Iterable[float], frequencies: Iterable[float]
                           ) -> tuple[list[float], list[float]] | None:
    """Return (times [s], omegas [rad/s]) of a profile's breakpoints, or None for 'constant'.

    Times count from the moment the profile takes effect. Raises ValueError naming the problem.
    """
    if kind not in PROFILE_KINDS:
        raise ValueError(f'excitation_profile must be one of {", ".join(PROFILE_KINDS)}, '
                         f'got {excerpt(kind)}')
    if kind == 'constant':
        return None
    times = [float(t) for t in times]
    frequencies = [float(w) for w in frequencies]
    spec = PARAMETER_SPECS['excitation_frequency']
    if not all(0.0 <= t <= MAX_PROFILE_TIME for t in times):
        raise ValueError(f'excitation_profile_times must lie in [0, {MAX_PROFILE_TIME:g}] s, '
                         f'got {list_text(times)}')
    if not all(math.isfinite(w) and spec.minimum <= w <= spec.maximum for w in frequencies):
        raise ValueError(f'excitation_profile_frequencies must lie in [{spec.minimum:g}, '
                         f'{spec.maximum:g}] rad/s, got {list_text(frequencies)}')
    if len(times) > MAX_PROFILE_POINTS or len(frequencies) > MAX_PROFILE_POINTS + 1:
        raise ValueError(f'excitation profile: at most {MAX_PROFILE_POINTS} points')
    counts = f'got {len(times)} times and {len(frequencies)} frequencies'
    if kind == 'ramp':
        if len(times) != 2 or len(frequencies) != 2:
            raise ValueError(f"excitation_profile 'ramp' needs times [t_a, t_b] and "
                             f'frequencies [omega_a, omega_b], {counts}')
        if not times[1] > times[0]:
            raise ValueError("excitation_profile 'ramp' needs t_b > t_a, got "
                             f'{list_text(times)}')
        return times, frequencies
    if kind == 'step':
        if not times or len(frequencies) != len(times) + 1:
            raise ValueError(f"excitation_profile 'step' needs n >= 1 step times and n + 1 "
                             f'frequencies (the first before t_1), {counts}')
        if any(b <= a for a, b in zip(times, times[1:])):
            raise ValueError("excitation_profile 'step' needs increasing times, got "
                             f'{list_text(times)}')
        return ([t for t in times for _ in (0, 1)],
                [frequencies[0]] + [w for w in frequencies[1:-1] for _ in (0, 1)]
                + [frequencies[-1]])
    if not times or len(frequencies) != len(times):
        raise ValueError(f"excitation_profile 'points' needs equally long, non-empty lists of "
                         f'times and frequencies, {counts}')
    if any(b < a for a, b in zip(times, times[1:])):
        raise ValueError("excitation_profile 'points' needs non-decreasing times, got "
                         f'{list_text(times)}')
    if any(a == b == c for a, b, c in zip(times, times[1:], times[2:])):
        raise ValueError("excitation_profile 'points': at most two equal consecutive times "
                         f'(a step), got {list_text(times)}')
    return times, frequencies


def _numbers(name: str, values: object, unit: str) -> tuple[float, ...]:
    """Return values as a tuple of floats, or raise ValueError naming the parameter."""
    try:
        if isinstance(values, (str, bytes)):
            raise TypeError
        # Anything may come in; what is not a list of numbers raises TypeError, caught below.
        return tuple(_number(value) for value in values)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        given = list_text(values) if isinstance(values, (list, tuple)) else repr(values)
        raise ValueError(f'{name} must be a list of numbers [{unit}], got {given}') from None


def _number(value: object) -> float:
    if isinstance(value, (bool, str, bytes)):
        raise TypeError
    return float(value)  # type: ignore[arg-type]  # what is no number raises, as wanted


@dataclass(frozen=True)
class ExcitationProfile:
    """omega(t) as a kind with its breakpoints (see the module docstring); validated on creation.

    frequency [rad/s] is omega under 'constant'; times [s] and frequencies [rad/s] are the
    breakpoints of the other kinds.
    """

    kind: str
    frequency: float
    times: tuple[float, ...] = ()
    frequencies: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        for name, unit in (('times', 's'), ('frequencies', 'rad/s')):
            object.__setattr__(self, name, _numbers(f'excitation_profile_{name}',
                                                    getattr(self, name), unit))
        excitation_breakpoints(self.kind, self.times, self.frequencies)

    def arrays(self, t_start: float, theta_start: float) -> Profile:
        """Return the model's profile arrays, in force from t_start with theta_start."""
        breakpoints = excitation_breakpoints(self.kind, self.times, self.frequencies)
        if breakpoints is None:
            return constant_profile(self.frequency, t_start, theta_start)
        times, omegas = breakpoints
        return piecewise_linear_profile([t_start + t for t in times], omegas, t_start,
                                        theta_start)

    def check_change_from(self, previous: 'ExcitationProfile') -> None:
        """Raise ValueError if omega alone changes while a non-constant profile is in force."""
        if self.kind != 'constant' and self.frequency != previous.frequency:
            raise ValueError(
                f"excitation_frequency applies only while excitation_profile is 'constant' "
                f"(now {self.kind!r}); set excitation_profile to 'constant' with it")
