"""Values said in one line: a list in full while it is short, then cut, with its length.

A refused command of a million values, or a refused profile of ten thousand points, must not
make a log line or an error message of megabytes. Nor may a value read from a file: a few
hundred bytes of YAML aliases stand for billions of elements, which repr() would write out
(or never finish writing), and a value can nest thousands of levels deep. excerpt() is the one
way a message quotes such a value.
"""

from typing import Any, cast, Iterable

SHOWN_VALUES = 6  # values of a long list shown before it is cut
EXCERPT_LENGTH = 80  # characters of a value quoted in a message, at most
CUT = '...'  # marks where an excerpt was cut
LONGEST_INTEGER_SHOWN = 200  # bits; a longer integer is said by its size (repr is quadratic)
_BRACKETS = {list: '[]', tuple: '()', dict: '{}', set: '{}', frozenset: '{}'}


def list_text(values: Iterable[object], shown: int = SHOWN_VALUES) -> str:
    """Return repr(list(values)) if it has at most `shown` items, else those and the count.

    Each item is an excerpt(), so an item that is itself long is cut too.
    """
    values = list(values)
    if len(values) <= shown:
        return '[' + ', '.join(map(excerpt, values)) + ']'
    return f'[{", ".join(map(excerpt, values[:shown]))}, ... ({len(values)} values)]'


def excerpt(value: object, length: int = EXCERPT_LENGTH) -> str:
    """Return repr(value) if it is at most `length` characters, else its start and '...'.

    Only about `length` characters are ever built, however large or deep the value is: lists,
    tuples, dicts and sets are walked item by item until the excerpt is full, text and bytes
    are cut before repr() sees them.
    """
    parts: list[str] = []
    _write(value, parts, length + 1)
    text = ''.join(parts)
    if len(text) <= length:
        return text
    return text[:max(0, length - len(CUT))] + CUT


def _write(value: object, parts: list[str], room: int) -> int:
    """Append the start of repr(value), `room` characters if it has them; return the room left.

    At most about `room` characters are appended; a result <= 0 means the excerpt is full.
    """
    if room <= 0:
        return room
    brackets = next((pair for kind, pair in _BRACKETS.items() if isinstance(value, kind)), None)
    if brackets is None or (isinstance(value, (set, frozenset)) and not value):
        text = _scalar(value, room)
        parts.append(text)
        return room - len(text)
    parts.append(brackets[0])
    room -= 1
    # A list, tuple or set here (brackets is set).
    items = value.items() if isinstance(value, dict) else cast(Iterable[Any], value)
    for index, item in enumerate(items):
        if room <= 0:
            return room
        if index:
            parts.append(', ')
            room -= 2
        if isinstance(value, dict):
            room = _write(item[0], parts, room)
            if room <= 0:
                return room
            parts.append(': ')
            room = _write(item[1], parts, room - 2)
        else:
            room = _write(item, parts, room)
    if isinstance(value, tuple) and len(value) == 1:
        parts.append(',')
        room -= 1
    parts.append(brackets[1])
    return room - 1


def _scalar(value: object, room: int) -> str:
    """repr() of a value that holds no others, cut to about `room` characters."""
    if isinstance(value, (str, bytes, bytearray)) and len(value) > room:
        return _cut_repr(value, room)  # longer than room, so the excerpt will be cut after it
    if isinstance(value, int) and not isinstance(value, bool):
        if value.bit_length() > LONGEST_INTEGER_SHOWN:
            return f'<an integer of {value.bit_length()} bits>'
    return repr(value)


def _cut_repr(value: str | bytes | bytearray, room: int) -> str:
    """repr() of value[:room], in the quotes repr(value) has, so that it starts repr(value).

    repr() picks double quotes for a text with a single quote and no double one, and the start
    of a text can hold a different mix from the whole. (A bytearray is left as repr() cuts it.)
    """
    text = repr(value[:room])
    if isinstance(value, str):
        body, quote = 1, '"' if "'" in value and '"' not in value else "'"
    elif isinstance(value, bytes):
        body, quote = 2, '"' if b"'" in value and b'"' not in value else "'"
    else:
        return text
    if text[-1] == quote:
        return text
    inner = text[body:-1]
    if quote == "'":  # the cut has a single quote and no double one: repr(value) escapes it
        inner = inner.replace("'", "\\'")
    return text[:body - 1] + quote + inner + quote
