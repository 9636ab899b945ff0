"""Calibration's result as the simulator's parameters file and as a table."""

import json
import textwrap
from typing import Optional, Sequence, TYPE_CHECKING

from rotor_impact_sim.studies.calibration_statistics import CONFIDENCE, FittedParameter

if TYPE_CHECKING:  # calibration imports this module
    from rotor_impact_sim.studies.calibration import Calibration


def yaml_number(value: float, digits: Optional[int] = None) -> str:
    """Write a float as YAML that ROS and PyYAML both read as a double (1.5e+06, not 1.5e6).

    digits: significant digits; None: as many as it takes to read back the same float.
    """
    text = repr(float(value)) if digits is None else f'{float(value):.{digits}g}'
    mantissa, _, exponent = text.partition('e')
    if '.' not in mantissa:
        mantissa += '.0'
    if not exponent:
        return mantissa
    return f'{mantissa}e{exponent if exponent[0] in "+-" else "+" + exponent}'


def _yaml_value(value) -> str:
    if isinstance(value, str):
        try:
            return yaml_number(float(value))  # PyYAML leaves 1.5e6 a string; ROS does not
        except ValueError:
            return json.dumps(value)
    if isinstance(value, float):
        return yaml_number(value)
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_yaml_value(v) for v in value) + ']'
    return json.dumps(value)


def _comment_lines(text: str) -> list:
    """Return text as YAML comment lines of at most 100 characters."""
    return ['# ' + line for line in textwrap.wrap(text, 98, break_on_hyphens=False)]


def interval_text(parameter: FittedParameter) -> str:
    """Return the parameter's interval as '[low, high]', or its status if it has none."""
    if parameter.has_interval:
        return f'[{parameter.low:.6g}, {parameter.high:.6g}]'
    return parameter.status


def parameters_file_text(values: dict, result: 'Calibration', bag: str, base: str,
                         notes: Sequence[str] = ()) -> str:
    """Return the simulator's parameters (values, flat) with the fitted ones as a ROS file.

    The layout of config/params.yaml: one '/**' section; the verdict and every note (notes:
    those of reading the record, then the fit's own) head it as comments, and each fitted
    line carries its interval, or why it has none, as a comment.
    """
    fitted = result.by_name()
    lines = [*_comment_lines(f'Fitted by `analyze calibrate` to {bag}: '
                             f'{", ".join(p.symbol for p in result.parameters)}; every other '
                             f'value as in {base}.'),
             *_comment_lines(f'Simultaneous {100 * CONFIDENCE:g} % intervals in the comments; '
                             f'rms residual {result.rms_residual:.3g}, '
                             f'{result.frequency_range[0]:.1f}-'
                             f'{result.frequency_range[1]:.1f} rad/s (docs/calibration.md).'),
             *_comment_lines(result.verdict.text())]
    for note in [*notes, *result.notes]:
        lines += _comment_lines('note: ' + note)
    lines += ['/**:', '  ros__parameters:']
    merged = dict(values)
    merged.update({name: p.value for name, p in fitted.items()})
    for name, value in merged.items():
        line = f'    {name}: '
        if name in fitted:
            parameter = fitted[name]
            line += (f'{yaml_number(value, 7)}  # {parameter.symbol} [{parameter.unit}], '
                     f'fitted: {interval_text(parameter)}')
        else:
            line += _yaml_value(value)
        lines.append(line)
    return '\n'.join(lines) + '\n'


def result_table(result: 'Calibration') -> str:
    """Return the fitted parameters as a text table: parameter, value, interval, unit."""
    rows = [('parameter', 'fitted', f'{100 * CONFIDENCE:g} % interval (all together)', 'unit')]
    for p in result.parameters:
        rows.append((f'{p.symbol} ({p.name})', f'{p.value:.6g}', interval_text(p), p.unit))
    widths = [max(len(row[i]) for row in rows) for i in range(4)]
    return '\n'.join('  '.join(cell.ljust(width) for cell, width in zip(row, widths)).rstrip()
                     for row in rows)
