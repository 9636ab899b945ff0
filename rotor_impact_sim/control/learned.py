"""What the refinement found at each steady omega (LearnedPairs), and its file.

The pairs are kept per omega (each accepted pair, each converged search), so that the next
visit to a speed within omega_band starts from the one found there (SteadyRefiner tries it
first, after the reference), with the resonance shift the schedule's adaptation applied. The
file is a clearance schedule like `analyze optimal`'s (the schedule reader reads it), plus the
casing p2p measured at each pair and at the scheduled one. Omega in rad/s, clearances and p2p
in m.
"""

import math
from os import PathLike
from pathlib import Path
from typing import Any, Dict, Optional, Tuple, Union

import yaml

from .command_shaper import Pair
from .schedule import ClearanceSchedule, ScheduleError

FilePath = Union[str, 'PathLike[str]']
# An entry: {'pair': (c_1, c_2), 'casing_p2p': its p2p, 'schedule_p2p': the scheduled pair's}
Entry = Dict[str, Any]


class LearnedPairs:
    """The best pairs found per omega, and the resonance shift; a YAML file like a schedule's."""

    def __init__(self, omega_band: float = 1.0) -> None:
        self.omega_band = float(omega_band)
        self.entries: Dict[float, Entry] = {}  # omega -> its entry
        self.resonance_shift = 0.0  # rad/s, as the schedule's adaptation last applied it
        self.version = 0  # counts the changes of the entries (a writer compares it)

    def nearest(self, omega: float) -> Optional[Tuple[float, Entry]]:
        """Return (omega, entry) of the learned omega nearest to omega within the band, or None."""
        near = [w for w in self.entries if abs(w - omega) <= self.omega_band]
        if not near:
            return None
        best = min(near, key=lambda w: abs(w - omega))
        return best, self.entries[best]

    def learn(self, omega: float, pair: Pair, casing_p2p: float,
              schedule_p2p: float) -> None:
        """Keep pair [m] with its p2p [m] at omega [rad/s]; it replaces one within the band."""
        found = self.nearest(omega)
        if found is not None:
            del self.entries[found[0]]
        self.version += 1
        self.entries[float(omega)] = {'pair': (float(pair[0]), float(pair[1])),
                                      'casing_p2p': float(casing_p2p),
                                      'schedule_p2p': float(schedule_p2p)}

    def document(self) -> Dict[str, Any]:
        """Return the YAML document: a schedule (omega, upper/lower_clearance) of the pairs."""
        entries = [{'omega': omega, 'upper_clearance': entry['pair'][0],
                    'lower_clearance': entry['pair'][1], 'casing_p2p': entry['casing_p2p'],
                    'schedule_casing_p2p': entry['schedule_p2p']}
                   for omega, entry in sorted(self.entries.items())]
        return {
            'description': 'Clearances c_1 (upper) and c_2 (lower) [m] the controller found on '
                           'the machine at steady omega [rad/s], each with the casing p2p it '
                           'measured there and that of the scheduled pair; resonance_shift: '
                           "the shift of the schedule's omega axis its adaptation applied.",
            'units': {'omega': 'rad/s', 'upper_clearance': 'm', 'lower_clearance': 'm',
                      'casing_p2p': 'm', 'schedule_casing_p2p': 'm', 'resonance_shift': 'rad/s'},
            'policy': 'linear',
            'omega_band': self.omega_band,
            'resonance_shift': float(self.resonance_shift),
            'schedule': entries,
        }

    def write(self, path: FilePath) -> None:
        """Write the file atomically (a temporary file renamed over it)."""
        target = Path(path)
        temporary = target.with_name(target.name + '.tmp')
        with open(temporary, 'w', encoding='utf-8') as stream:
            stream.write('# Learned by the clearance controller at steady speeds.\n')
            yaml.safe_dump(self.document(), stream, sort_keys=False)
        temporary.replace(target)

    @classmethod
    def read(cls, path: FilePath, omega_band: float = 1.0) -> 'LearnedPairs':
        """Read a file written by write(); ValueError names the file and the problem.

        The file is read as a clearance schedule (the same checks), plus its p2p columns.
        """
        schedule = ClearanceSchedule.from_file(path, policy='linear')
        with open(path, encoding='utf-8') as stream:
            document = yaml.safe_load(stream)
        learned = cls(omega_band)
        try:
            learned.resonance_shift = _finite(document.get('resonance_shift', 0.0))
            for index, entry in enumerate(document['schedule']):
                learned.entries[float(schedule.omegas[index])] = {
                    'pair': (float(schedule.upper[index]), float(schedule.lower[index])),
                    'casing_p2p': _finite(entry['casing_p2p']),
                    'schedule_p2p': _finite(entry['schedule_casing_p2p'])}
        except (KeyError, TypeError, ValueError):
            raise ScheduleError(f'{path}: not a learned schedule: every entry needs the numbers '
                                'casing_p2p and schedule_casing_p2p') from None
        return learned


def _finite(value: Any) -> float:
    if isinstance(value, bool):
        raise ValueError(value)
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(value)
    return number
