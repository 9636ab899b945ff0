"""Finding and reading the package's files: config/params.yaml and friends, without ROS.

The same YAML the simulator node loads (`/**: ros__parameters: ...`) gives the offline tools
their defaults, so a parameter changed there changes both.
"""

import os
from pathlib import Path
import sys

import yaml

from .parameters import ModelParameters, ParameterError

PACKAGE = 'rotor_impact_sim'


def share_file(relative):
    """Path of a file installed under share/rotor_impact_sim (or in this source checkout).

    Looks, in order: the ament index (a colcon or ROS install), the Python prefix's share/
    (a pip install), the source tree this module sits in.
    """
    candidates = []
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(Path(get_package_share_directory(PACKAGE)) / relative)
    except Exception:  # not a ROS environment, or the package is not in the index
        pass
    candidates.append(Path(sys.prefix) / 'share' / PACKAGE / relative)
    candidates.append(Path(__file__).resolve().parents[2] / relative)
    for path in candidates:
        if path.is_file():
            return path
    raise FileNotFoundError(
        f'{relative} not found in: ' + ', '.join(str(p) for p in candidates))


def read_ros_parameters(path):
    """Return the parameters dict of a ROS 2 parameters file ('/**' or the first node)."""
    with open(path, encoding='utf-8') as stream:
        document = yaml.safe_load(stream) or {}
    if not isinstance(document, dict):
        raise ParameterError(f'{path}: expected a mapping of node names, got {document!r}')
    for key in ('/**', *document):
        entry = document.get(key)
        if isinstance(entry, dict) and isinstance(entry.get('ros__parameters'), dict):
            return dict(entry['ros__parameters'])
    raise ParameterError(f'{path}: no "<node>: ros__parameters:" section')


def _ros_number(value):
    """ROS reads 1.5e6 as a double; YAML 1.1 (PyYAML) reads it as a string. Follow ROS."""
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def load_model_parameters(path=None, **overrides):
    """Return ModelParameters from a params file (default config/params.yaml) and overrides.

    Keys that are not model parameters (the node's run settings) are ignored; the overrides
    are validated like everything else.
    """
    path = Path(path) if path is not None else share_file(os.path.join('config', 'params.yaml'))
    values = read_ros_parameters(path)
    known = ModelParameters().as_dict()
    model = {k: _ros_number(v) for k, v in values.items() if k in known}
    model.update(overrides)
    return ModelParameters.from_mapping(model)
