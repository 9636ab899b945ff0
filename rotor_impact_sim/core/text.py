"""Values said in one line: a list in full while it is short, then cut, with its length.

A refused command of a million values, or a refused profile of ten thousand points, must not
make a log line or an error message of megabytes.
"""

from typing import Iterable

SHOWN_VALUES = 6  # values of a long list shown before it is cut


def list_text(values: Iterable, shown: int = SHOWN_VALUES) -> str:
    """Return repr(list(values)) if it has at most `shown` items, else those and the count."""
    values = list(values)
    if len(values) <= shown:
        return repr(values)
    return f'[{", ".join(map(repr, values[:shown]))}, ... ({len(values)} values)]'
