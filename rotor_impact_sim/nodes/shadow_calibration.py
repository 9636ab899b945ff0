"""The shadow node's recalibration on drift: `analyze calibrate` run as a child process.

Why a child process and not a call: nodes/ may not import studies/ (the layout keeps the
offline work out of the running twin), and moving the calibration (a dozen modules of
studies/) below both would move most of studies/ for one caller. A child also keeps the fit
(seconds to minutes of CPU, scipy's least squares over hundreds of runs of the model) out of
the node's process, where it would hold the GIL beside the subscriptions, and it runs the
very command a user runs by hand, with its own checks and verdict.

The recent window the shadow kept (its history: the measured baseplate and casing positions
and the clearances in force) is written as a small bag with the package's own BagWriter, the
model as a ROS parameters file, and `python -m rotor_impact_sim.studies.cli calibrate` fits
it. The outcome is one line for the diagnostics and the log: the fitted values that differ
from the model's, the calibration's refusal (it needs a run from rest with the excitation
sweeping the resonances: a window of a machine at a steady speed is refused, and the line
says why), or its failure.
"""

import math
from pathlib import Path
import subprocess
import sys
import tempfile

import numpy as np
from rclpy.serialization import serialize_message
from rotor_impact_sim.bag import BagWriter, QosProfile
from rotor_impact_sim.core import ModelParameters
from rotor_impact_sim.core.config import read_ros_parameters
from rotor_impact_sim.interface import ros_conversions as conv, topics
from rotor_impact_sim.interface.codec import OneJointState
from rotor_impact_sim.shadow import observer as ob
import yaml

CALIBRATION_TIMEOUT = 1800.0  # s of wall clock the child may take
NOT_EXPLAINED = 3  # analyze calibrate's exit code: fitted, but the model misses the record
RELATIVE_CHANGE = 1e-3  # fitted values closer than this to the model's are not reported


def write_window(directory: Path, rows: np.ndarray, clearances) -> Path:
    """Write the kept samples (observer.M_* columns) as a bag of the machine's topics."""
    bag_path = directory / 'window'
    bag = BagWriter(bag_path, compression='none')
    try:
        casing = bag.add_topic('/' + topics.STATE_TOPICS[conv.CASING], topics.JOINT_STATE_TYPE,
                               [QosProfile()])
        baseplate = bag.add_topic('/' + topics.STATE_TOPICS[conv.BASEPLATE],
                                  topics.JOINT_STATE_TYPE, [QosProfile()])
        clearance = bag.add_topic('/' + topics.CLEARANCE_STATE, topics.ARRAY_TYPE,
                                  [QosProfile(durability='transient_local', depth=1)])
        codecs = {casing: OneJointState(conv.CASING), baseplate: OneJointState(conv.BASEPLATE)}
        first = int(round(rows[0, ob.M_TIME] * 1e9))
        bag.write(clearance, first, first, serialize_message(conv.clearance_message(*clearances)))
        for row in rows:
            stamp = int(round(row[ob.M_TIME] * 1e9))
            for topic, position, velocity in (
                    (casing, row[ob.M_CASING_POSITION], 0.0),
                    (baseplate, row[ob.M_BASEPLATE_POSITION], row[ob.M_BASEPLATE_VELOCITY])):
                if math.isfinite(position):
                    velocity = velocity if math.isfinite(velocity) else 0.0
                    bag.write(topic, stamp, stamp,
                              codecs[topic].encode(stamp, position, velocity, 0.0))
    finally:
        bag.close()
    return bag_path


def recalibrate(rows: np.ndarray, params: ModelParameters, clearances) -> str:
    """Run analyze calibrate on the kept samples; return its outcome in one line."""
    if rows.shape[0] < 2:
        return 'nothing kept to calibrate on'
    with tempfile.TemporaryDirectory(prefix='shadow_calibration_') as scratch:
        directory = Path(scratch)
        bag = write_window(directory, rows, tuple(float(c) for c in clearances))
        params_file = directory / 'model.yaml'
        params_file.write_text(yaml.safe_dump({'/**': {'ros__parameters': params.as_dict()}}))
        fitted = directory / 'fitted.yaml'
        span = f'{rows[0, ob.M_TIME]:.2f}-{rows[-1, ob.M_TIME]:.2f} s'
        try:
            done = subprocess.run(
                [sys.executable, '-m', 'rotor_impact_sim.studies.cli', 'calibrate', str(bag),
                 '--params', str(params_file), '--out', str(fitted), '--no-progress'],
                capture_output=True, text=True, timeout=CALIBRATION_TIMEOUT)
        except subprocess.TimeoutExpired:
            return f'the calibration of {span} took over {CALIBRATION_TIMEOUT:g} s: stopped'
        last = (done.stderr.strip().splitlines() or ['(no message)'])[-1]
        if done.returncode not in (0, NOT_EXPLAINED):
            return f'the calibration of {span} refused or failed (exit {done.returncode}): {last}'
        values = read_ros_parameters(fitted)
        old = params.as_dict()
        changed = [f'{name} {old[name]:.4g} -> {value:.4g}' for name, value in values.items()
                   if name in old and isinstance(value, float) and isinstance(old[name], float)
                   and abs(value - old[name]) > RELATIVE_CHANGE * abs(old[name])]
        verdict = ('the model explains the window' if done.returncode == 0
                   else 'but the model does not explain the window')
        return (f'fitted to {span}, {verdict}: '
                + (', '.join(changed) if changed else 'no value changed'))
