"""The clearance schedule: omega [rad/s] -> clearances (c_1, c_2) [m], from `analyze optimal`.

Two kinds of file, both YAML written by `analyze optimal --schedule FILE` (keys description,
units, parameters, settings, policy, clearances_tried, schedule: a list of entries):

- c_1 = c_2, as in the paper: entries {omega, clearance, casing_p2p, impacts_in_window,
  no_stop_casing_p2p}, the per-omega optima from rest; config/clearance_schedule_symmetric.yaml
  for the default parameters;
- independent stops (`--independent-stops`): entries {omega, upper_clearance,
  lower_clearance, ...}, robust pairs joined by a smooth path (studies/clearance_path.py);
  config/clearance_schedule.yaml, the controller's default.

Only `schedule` with omega and either clearance or both upper_clearance and lower_clearance
is required (impacts_in_window and no_stop_casing_p2p, if every entry has them, give the
model's free response that control/adaptation.py compares the casing with); `units`, if
given, must say rad/s and m; `policy`, if given, says how the file is meant to be read
(below), which the reader follows unless told otherwise. Every problem is a ScheduleError
that names the file and the entry.

Two ways to read between the entries, each stop on its own:

- 'linear': linear interpolation of the clearances, held at the end values outside the range
  (what the independent-stops files ask for: their entries are robust already);
- 'cliff_aware' (what the c_1 = c_2 files ask for), which reads two kinds of entry differently:

  * an entry whose best run had impacts is an optimum, and just above it is a cliff: the
    casing p2p against clearance rises gently below the optimal clearance and jumps (the
    impact regime is lost) just above it. Between two such entries the smaller clearance is
    the safe side;
  * an entry whose best run had no impacts is only a lower bound: the stops were not touched
    (from rest) at that clearance or any larger one, all with the same p2p, and the file holds
    the smallest of that tie. Smaller clearances can start a violent impact regime (at
    92-96 rad/s for the default parameters, 15-20 mm against 6-8 mm without impacts). So
    there the clearance in force is kept if it is larger, never closed onto a body that swings
    freely nor opened to release one that is impacting (which causes a transient). Between
    two such entries the larger bound counts; between one of each kind, the optimum.

  Outside the entries' range the end entry applies.
"""

import math
from os import PathLike
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import yaml

from .command_shaper import Pair
from ..core.config import read_yaml_file, SpecialFileError
from ..core.text import excerpt

Values = Union[Sequence[float], np.ndarray]

POLICIES = ('cliff_aware', 'linear')
FILE_POLICY = 'file'  # read the policy from the file's 'policy' key (default cliff_aware)
MAX_CLEARANCE = 1.0  # m; a schedule value above this is surely not in metres


class ScheduleError(ValueError):
    """A schedule file could not be used; the message names the file and the problem."""


class ClearanceSchedule:
    """Clearances (c_1, c_2) [m] as a function of omega [rad/s], read between entries by `policy`.

    upper, lower: c_1 and c_2 of each entry; a file with one `clearance` per entry (c_1 = c_2,
    as in the paper) gives both the same values.
    """

    def __init__(self, omegas: Values, upper: Values, lower: Optional[Values] = None, *,
                 impacts: Optional[Values] = None, free_p2p: Optional[Values] = None,
                 source: str = 'schedule', policy: str = 'cliff_aware') -> None:
        omegas = np.asarray(omegas, dtype=float)
        upper = np.asarray(upper, dtype=float)
        lower_given = lower is not None
        lower = np.asarray(lower, dtype=float) if lower_given else upper.copy()
        if (omegas.ndim != 1 or omegas.shape != upper.shape or omegas.shape != lower.shape
                or omegas.size == 0):
            raise ScheduleError(f'{source}: needs equally many omegas and clearances (>= 1)')
        if not (np.all(np.isfinite(omegas)) and np.all(np.isfinite(upper))
                and np.all(np.isfinite(lower))):
            raise ScheduleError(f'{source}: omegas and clearances must be finite')
        if np.any(np.diff(omegas) <= 0.0):
            index = int(np.nonzero(np.diff(omegas) <= 0.0)[0][0]) + 1
            raise ScheduleError(f'{source}: omega must increase from entry to entry; entry '
                                f'{index} has {omegas[index]:g} rad/s after '
                                f'{omegas[index - 1]:g} rad/s')
        names = ('clearance', 'lower clearance') if lower_given else ('clearance',)
        for name, values in zip(names, (upper, lower)):
            bad = np.nonzero((values <= 0.0) | (values > MAX_CLEARANCE))[0]
            if bad.size:
                raise ScheduleError(f'{source}: entry {int(bad[0])} has {name} '
                                    f'{values[bad[0]]:g}; clearances are in m, > 0 and <= '
                                    f'{MAX_CLEARANCE:g} m')
        if policy not in POLICIES:
            raise ValueError(f'policy must be one of {", ".join(POLICIES)}, got {policy!r}')
        self.omegas = omegas
        self.upper = upper
        self.lower = lower
        # Without impact counts every entry counts as an optimum.
        self.with_impacts = (np.ones(omegas.shape, dtype=bool) if impacts is None
                             else np.asarray(impacts, dtype=float) > 0)  # any count fits
        if self.with_impacts.shape != omegas.shape:
            raise ScheduleError(f'{source}: needs one impact count per entry')
        # The model's casing p2p without stop contact [m], per entry; None if not known.
        self.free_p2p: Optional[np.ndarray] = (None if free_p2p is None
                                               else np.asarray(free_p2p, dtype=float))
        if self.free_p2p is not None and self.free_p2p.shape != omegas.shape:
            raise ScheduleError(f'{source}: needs one no_stop_casing_p2p per entry')
        self.impacts_known = impacts is not None
        self.source = str(source)
        self.policy = policy

    @property
    def independent_stops(self) -> bool:
        """True if some entry sets c_1 and c_2 differently."""
        return bool(np.any(self.upper != self.lower))

    @classmethod
    def from_file(cls, path: Union[str, 'PathLike[str]'],
                  policy: str = FILE_POLICY) -> 'ClearanceSchedule':
        """Read a schedule YAML; raise ScheduleError naming the file and the problem.

        policy: one of POLICIES, or FILE_POLICY for the file's own 'policy' key (written by
        `analyze optimal`); where the file has none, linear for pairs and cliff_aware for
        c_1 = c_2 entries.
        """
        path = Path(path)
        try:
            document = read_yaml_file(path)
        except OSError as error:
            raise ScheduleError(f'{path}: cannot read the schedule file: '
                                f'{error.strerror or error}') from None
        except UnicodeDecodeError as error:
            raise ScheduleError(f'{path}: not UTF-8 text (byte {error.start}): not a schedule '
                                'file') from None
        except SpecialFileError as error:
            raise ScheduleError(str(error)) from None
        except yaml.YAMLError as error:
            reason = ' '.join(str(error).split())  # one line: PyYAML's span lines
            raise ScheduleError(f'{path}: not valid YAML: {reason}') from None
        if not isinstance(document, dict) or 'schedule' not in document:
            raise ScheduleError(f'{path}: not a clearance schedule (expected a mapping with a '
                                "'schedule' list, as `analyze optimal` writes)")
        units = document.get('units')
        if units is not None:
            if not isinstance(units, dict):
                raise ScheduleError(f'{path}: units must be a mapping, got {excerpt(units)}')
            for key, unit in (('omega', 'rad/s'), ('clearance', 'm'),
                              ('upper_clearance', 'm'), ('lower_clearance', 'm')):
                if key in units and units[key] != unit:
                    raise ScheduleError(f'{path}: {key} must be in {unit}, the file says '
                                        f'{excerpt(units[key])}')
        if policy == FILE_POLICY:
            # Without a 'policy' key: pairs are read linearly (they come robust already),
            # c_1 = c_2 optima cliff-aware.
            entries = document['schedule']
            pairs = isinstance(entries, list) and any(
                isinstance(e, dict) and 'upper_clearance' in e for e in entries)
            policy = document.get('policy', 'linear' if pairs else 'cliff_aware')
            if policy not in POLICIES:
                raise ScheduleError(f'{path}: policy must be one of {", ".join(POLICIES)}, the '
                                    f'file says {excerpt(policy)}')
        entries = document['schedule']
        if not isinstance(entries, list) or not entries:
            raise ScheduleError(f'{path}: schedule must be a non-empty list of entries')
        omegas: List[float] = []
        upper: List[float] = []
        lower: List[float] = []
        impacts: Optional[List[int]] = []
        free_p2p: Optional[List[float]] = []
        for index, entry in enumerate(entries):
            if not isinstance(entry, dict):
                raise ScheduleError(f'{path}: schedule entry {index} is not a mapping: '
                                    f'{excerpt(entry)}')
            keys = _clearance_keys(entry)
            if keys is None:
                raise ScheduleError(f"{path}: schedule entry {index} needs 'clearance' or "
                                    "both 'upper_clearance' and 'lower_clearance'")
            if 'omega' not in entry:
                raise ScheduleError(f"{path}: schedule entry {index} has no 'omega'")
            try:
                omegas.append(_number(entry['omega']))
                upper.append(_number(entry[keys[0]]))
                lower.append(_number(entry[keys[1]]))
                if impacts is not None and 'impacts_in_window' in entry:
                    impacts.append(int(_number(entry['impacts_in_window'])))
                else:
                    impacts = None
                if free_p2p is not None and 'no_stop_casing_p2p' in entry:
                    free_p2p.append(_number(entry['no_stop_casing_p2p']))
                else:
                    free_p2p = None
            except (TypeError, ValueError, OverflowError):  # int(.inf) overflows
                raise ScheduleError(f'{path}: schedule entry {index} has a value that is not a '
                                    f'number: {excerpt(entry)}') from None
        return cls(omegas, upper, lower, impacts=impacts, free_p2p=free_p2p, source=str(path),
                   policy=policy)

    @property
    def omega_range(self) -> Pair:
        """(lowest, highest) omega [rad/s] of the entries."""
        return float(self.omegas[0]), float(self.omegas[-1])

    def clearances(self, omega: float,
                   current: Optional[Tuple[Optional[float], Optional[float]]] = None) -> Pair:
        """Return (c_1, c_2) [m] for omega [rad/s], given the pair in force (current, m).

        current matters only for 'cliff_aware' entries without impacts (see the module);
        each stop is read on its own.
        """
        upper, lower = (None, None) if current is None else current
        return self._read(self.upper, omega, upper), self._read(self.lower, omega, lower)

    def leaves_free(self, omega: float) -> bool:
        """Whether the model's body reaches no stop at the pairs read at omega [rad/s].

        False where the file gives no impact counts, and outside the entries (the end entry is
        held there, not the model's pair for that omega).
        """
        return self.impacts_known and free_between(self.omegas, ~self.with_impacts, omega)

    def _read(self, values: np.ndarray, omega: float, current: Optional[float]) -> float:
        omegas = self.omegas
        if self.policy == 'linear':
            return float(np.interp(omega, omegas, values))
        index = int(np.searchsorted(omegas, omega, side='left'))
        if index < omegas.size and omegas[index] == omega:
            around = [index]
        elif index == 0 or index == omegas.size:
            around = [min(index, omegas.size - 1)]
        else:
            around = [index - 1, index]
        optima = [values[i] for i in around if self.with_impacts[i]]
        if optima:
            return float(min(optima))
        bound = max(values[i] for i in around)
        return float(bound if current is None else max(bound, current))


def free_between(omegas: np.ndarray, free: np.ndarray, omega: float) -> bool:
    """Whether the entries read at omega [rad/s] all leave the body free (free per entry).

    False outside the entries: the end entry is held there, not the model's pair for omega.
    """
    index = int(np.searchsorted(omegas, omega, side='left'))
    if index < omegas.size and omegas[index] == omega:
        return bool(free[index])
    if index == 0 or index == omegas.size:
        return False
    return bool(free[index - 1] and free[index])


def _clearance_keys(entry: Dict[str, Any]) -> Optional[Tuple[str, str]]:
    if 'upper_clearance' in entry and 'lower_clearance' in entry:
        return 'upper_clearance', 'lower_clearance'
    if 'clearance' in entry:
        return 'clearance', 'clearance'
    return None


def _number(value: Any) -> float:
    if isinstance(value, bool):
        raise ValueError(value)
    number = float(value)  # YAML 1.1 reads '1.5e6' as a string; float() reads it as ROS does
    if not math.isfinite(number):
        raise ValueError(value)
    return number
