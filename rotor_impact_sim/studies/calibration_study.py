"""The calibration's recovery study: known plants, their runs as bags, the fits.

    python -m rotor_impact_sim.studies.calibration_study --twin nominal --docs docs

For each plant (the nominal machine and one parameter changed at a time) it records the
calibration run (config/calibration_run.yaml: a 60-s ramp of omega through both resonances,
the stops wide open) as a bag: written offline from a Simulation advanced tick by tick as the
simulator node advances it, or, for the plants named by --twin, recorded by the real twin
(`rotor-impact-twin --no-controller`: real processes at real time). Each bag is fitted as
`analyze calibrate --add-sensor-noise 1e-6 --seed <plant number>` fits it (the same
functions), and once without the noise. Then: a coverage study (the nominal bag with
--coverage noise draws), and what the data cannot answer (omega constant, a ramp above the
lower mode, parameters the response does not tell apart). The tables are printed, and written
into docs/calibration.md between its markers with --docs; --keep DIR keeps the bags, and
--recorded DIR fits the bags kept there again.
"""

import argparse
import functools
import math
import os
from pathlib import Path
import random
import subprocess
import sys
import tempfile
import time

import numpy as np
from rotor_impact_sim.core.command_line import path_argument
from rotor_impact_sim.core.config import load_model_parameters, read_ros_parameters, share_file
from rotor_impact_sim.core.excitation import ExcitationProfile
from rotor_impact_sim.core.parameters import ModelParameters
from rotor_impact_sim.core.simulation import Simulation, TICK
from rotor_impact_sim.studies import calibration
from rotor_impact_sim.studies.recorded_runs import find_gaps

RUN_FILE = 'config/calibration_run.yaml'  # the run a user should record (docs/calibration.md)
DURATION = 60.0  # s
PUBLISH_RATE = 1000.0  # Hz, the simulator's default
SENSOR_NOISE = 1e-6  # m rms: a good displacement sensor (eddy-current probe, ~1 um)
COVERAGE_SEEDS = 20
PLANTS = (
    ('nominal', {}),
    ('k_1 +10 %', {'suspension_stiffness': 1.65e6}),
    ('k_1 -10 %', {'suspension_stiffness': 1.35e6}),
    ('k_t +15 %', {'coupling_stiffness': 9.2e4}),
    ('k_t -15 %', {'coupling_stiffness': 6.8e4}),
    ('m_t +15 %', {'impact_mass': 28.75}),
    ('m_t -15 %', {'impact_mass': 21.25}),
    ('b x2', {'suspension_damping': 3000.0}),
)
MARKERS = ('<!-- recovery-study:begin -->', '<!-- recovery-study:end -->')
# The verdict study: (bag name, how the plant differs from the base, its changes, recorder).
# The first five are of the model's form (the fitted parameters changed); the others differ
# in what the fit takes as known, or lie beyond the search bounds.
VERDICT_PLANTS = (
    ('form1', 'k_1 +7 %, k_t -11 %',
     {'suspension_stiffness': 1.605e6, 'coupling_stiffness': 7.12e4}, 'offline'),
    ('form2', 'k_1 -4 %, b +13 %, m_t -9 %',
     {'suspension_stiffness': 1.44e6, 'suspension_damping': 1695.0, 'impact_mass': 22.75},
     'twin'),
    ('form3', 'k_1 -12 %, b -6 %, k_t +9 %, m_t +12 %',
     {'suspension_stiffness': 1.32e6, 'suspension_damping': 1410.0,
      'coupling_stiffness': 8.72e4, 'impact_mass': 28.0}, 'offline'),
    ('form4', 'k_t +14 %, m_t +5 %', {'coupling_stiffness': 9.12e4, 'impact_mass': 26.25},
     'twin'),
    ('form5', 'k_1 +11 %, b -10 %, k_t -6 %, m_t -13 %',
     {'suspension_stiffness': 1.665e6, 'suspension_damping': 1350.0,
      'coupling_stiffness': 7.52e4, 'impact_mass': 21.75}, 'offline'),
    ('form6', 'k_t +40 %, m_t -30 %', {'coupling_stiffness': 1.12e5, 'impact_mass': 17.5},
     'offline'),
    ('bt40', 'b_t = 40 N s/m (known: 0)', {'coupling_damping': 40.0}, 'twin'),
    ('bt10', 'b_t = 10 N s/m (known: 0)', {'coupling_damping': 10.0}, 'twin'),
    ('bt1', 'b_t = 1 N s/m (known: 0)', {'coupling_damping': 1.0}, 'offline'),
    ('m104', 'm = 104 kg (known: 100)', {'casing_mass': 104.0}, 'twin'),
    ('b_x5.2', 'b x5.2, beyond the search bound', {'suspension_damping': 7800.0}, 'twin'),
    ('k1_x2.8', 'k_1 x2.8 (the upper mode above the band)',
     {'suspension_stiffness': 4.2e6}, 'twin'),
    ('eT_x3', 'e_T x3 (known: 2 mm)', {'eccentricity': 6e-3}, 'offline'),
)
VERDICT_MARKERS = ('<!-- verdict-study:begin -->', '<!-- verdict-study:end -->')
FIGURES = {'form2': 'calibration_residuals_good.png', 'bt40': 'calibration_residuals_bad.png'}
T0_NS = 1_700_000_000 * 10 ** 9  # receive times of an offline bag: an arbitrary epoch


def calibration_run() -> tuple:
    """Return (ModelParameters, ExcitationProfile) of the calibration run, RUN_FILE."""
    path = share_file(RUN_FILE)
    values = read_ros_parameters(path, 'simulator')
    params = load_model_parameters(path)
    return params, ExcitationProfile(values['excitation_profile'],
                                     params.excitation_frequency,
                                     values['excitation_profile_times'],
                                     values['excitation_profile_frequencies'])


def simulated_ticks(params: ModelParameters, profile: ExcitationProfile,
                    duration: float = DURATION, rate: float = PUBLISH_RATE) -> np.ndarray:
    """Return the simulator's tick samples (TICK columns) at k / rate, k = 0 ... duration * rate.

    A Simulation advanced tick by tick, as the simulator node advances it.
    """
    simulation = Simulation(params)
    simulation.apply_excitation(profile)
    rows = np.empty((int(round(duration * rate)) + 1, len(TICK)))
    simulation.tick_sample(rows[0])
    for k in range(1, rows.shape[0]):
        simulation.advance_to(k / rate, rows[k])
    return rows


def write_states_bag(directory: Path, rows: np.ndarray, clearances, joints=None) -> Path:
    """Write the bag the recorder would write of the simulator's ticks, offline (no DDS).

    rows: tick samples (simulated_ticks); the first, at t = 0, is not published (the node's
    first state is one tick after the start). clearances: (t [s], c_1, c_2) of each
    clearance/state message (the node publishes on change and once a second). joints: the
    states to write (default all four), with the twin's topic names, types, offered QoS and
    message definitions. Not written: /diagnostics and the topics' type hashes, which only a
    live publisher has; calibration reads neither.
    """
    from rclpy.serialization import serialize_message
    from rotor_impact_sim.bag import BagWriter, QosProfile
    from rotor_impact_sim.bag.message_definitions import full_text
    from rotor_impact_sim.interface import ros_conversions as conv, topics
    from rotor_impact_sim.interface.codec import OneJointState
    joints = conv.JOINT_NAMES if joints is None else joints
    joint_state = 'sensor_msgs/msg/JointState'
    clearance_type = 'std_msgs/msg/Float64MultiArray'
    columns = {conv.CASING: ('casing_position', 'casing_velocity'),
               conv.IMPACT_BODY: ('impact_body_position', 'impact_body_velocity'),
               conv.ROTOR: ('rotor_angle', 'rotor_speed'),
               conv.BASEPLATE: ('baseplate_position', 'baseplate_velocity')}
    impact = rows[:, TICK['upper_contact_force']] + rows[:, TICK['lower_contact_force']]
    efforts = {conv.CASING: 0.0 - impact, conv.IMPACT_BODY: impact,
               conv.ROTOR: rows[:, TICK['motor_torque']],
               conv.BASEPLATE: rows[:, TICK['suspension_force']]}
    stamps = np.round(rows[:, TICK['t']] * 1e9).astype(np.int64)
    messages = []  # (log time, channel, bytes)
    bag = BagWriter(directory)
    try:
        for joint in joints:
            channel = bag.add_topic('/' + topics.STATE_TOPICS[joint], joint_state,
                                    [QosProfile(depth=10)], '', full_text(joint_state))
            codec = OneJointState(joint)
            position, velocity = (rows[:, TICK[name]] for name in columns[joint])
            messages += [(int(stamp), channel, codec.encode(int(stamp), *fields))
                         for stamp, *fields in zip(stamps[1:], position[1:], velocity[1:],
                                                   efforts[joint][1:])]
        channel = bag.add_topic('/' + topics.CLEARANCE_STATE, clearance_type,
                                [QosProfile(depth=1, durability='transient_local')], '',
                                full_text(clearance_type))
        messages += [(round(t * 1e9), channel,
                      serialize_message(conv.clearance_message(upper, lower)))
                     for t, upper, lower in clearances]
        for stamp, channel, data in sorted(messages, key=lambda message: message[0]):
            bag.write(channel, T0_NS + stamp, T0_NS + stamp, data)
    finally:
        bag.close()
    return directory


def write_run_bag(directory: Path, params: ModelParameters, profile: ExcitationProfile,
                  duration: float = DURATION) -> Path:
    """Write the bag of a simulator run with fixed clearances, offline (write_states_bag)."""
    clearances = [(float(t), params.upper_clearance, params.lower_clearance)
                  for t in np.arange(0.0, duration + 1e-9, 1.0)]
    return write_states_bag(directory, simulated_ticks(params, profile, duration), clearances)


def parameters_file(path: Path, params: ModelParameters, profile: ExcitationProfile) -> Path:
    """Write a simulator parameters file for a plant and an excitation profile."""
    lines = ['/**:', '  ros__parameters:']
    for name, value in params.as_dict().items():
        text = value if isinstance(value, str) else calibration.yaml_number(value)
        lines.append(f'    {name}: {text}')
    lines += [f'    excitation_profile: {profile.kind}',
              '    excitation_profile_times: [' + ', '.join(
                  calibration.yaml_number(t) for t in profile.times) + ']',
              '    excitation_profile_frequencies: [' + ', '.join(
                  calibration.yaml_number(w) for w in profile.frequencies) + ']']
    path.write_text('\n'.join(lines) + '\n', encoding='utf-8')
    return path


def record_with_twin(directory: Path, params: ModelParameters, profile: ExcitationProfile,
                     duration: float = DURATION) -> Path:
    """Record the run with the real twin (its processes, DDS on loopback, real time)."""
    params_path = parameters_file(directory.with_suffix('.yaml'), params, profile)
    environment = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                       ROS_DOMAIN_ID=os.environ.get('ROS_DOMAIN_ID',
                                                    str(random.randint(150, 199))))
    command = [sys.executable, '-m', 'rotor_impact_sim.tools.twin', '--params', str(params_path),
               '--duration', str(duration), '--bag', str(directory), '--no-controller']
    log = directory.with_suffix('.log')
    with open(log, 'w', encoding='utf-8') as stream:
        code = subprocess.call(command, stdout=stream, stderr=subprocess.STDOUT,
                               env=environment)
    if code != 0:
        raise RuntimeError(f'the twin ended with exit code {code}; see {log}')
    return directory


@functools.lru_cache(maxsize=None)
def _recording(bag):
    """Read a bag once: the coverage draws and the tables fit the same bags many times."""
    return calibration.read_recording(bag)[0]


def _fit(bag, base, noise, seed):
    recording = _recording(bag)
    if noise:
        recording = calibration.with_sensor_noise(recording, noise, seed)
    return recording, calibration.calibrate(recording, base)


def _format(value):
    return f'{value:.6g}' if math.isfinite(value) else 'inf'


def recovery_rows(bags: dict, base: ModelParameters, noise: float) -> list:
    """Markdown rows: plant, source, parameter, true, fitted, interval, inside?, error/sigma."""
    rows = []
    for number, (plant, changes) in enumerate(PLANTS):
        bag, source = bags[plant]
        truth = base.replace(**changes)
        started = time.perf_counter()
        _, result = _fit(bag, base, noise, number)
        print(f'{plant}: {result.simulations} runs, {time.perf_counter() - started:.1f} s, '
              f'rms residual {result.rms_residual:.3g}', file=sys.stderr)
        rows += [recovery_row(plant, source, p, getattr(truth, p.name))
                 for p in result.parameters]
    return rows


def recovery_row(plant: str, source: str, parameter: calibration.FittedParameter,
                 true: float) -> str:
    """Return one Markdown row of recovery_rows; without an interval, its status instead.

    A parameter without a valid interval has no valid sigma either: the inside? and the
    (fitted - true) / sigma columns stay empty.
    """
    start = (f'| {plant} | {source} | {parameter.symbol} [{parameter.unit}] | '
             f'{_format(true)} | {_format(parameter.value)} | '
             f'{calibration.interval_text(parameter)} |')
    if not parameter.has_interval:
        return start + ' | |'
    z = math.log(parameter.value / true) / parameter.relative_error
    return start + f' {"yes" if parameter.contains(true) else "**no**"} | {z:+.2f} |'


def exact_rows(bags: dict, base: ModelParameters) -> list:
    """Markdown rows: plant, source, the relative error of each fitted parameter, residual."""
    rows = []
    for plant, changes in PLANTS:
        bag, source = bags[plant]
        truth = base.replace(**changes)
        _, result = _fit(bag, base, 0.0, 0)
        errors = ' | '.join(f'{p.value / getattr(truth, p.name) - 1:+.1e}'
                            for p in result.parameters)
        rows.append(f'| {plant} | {source} | {errors} | {result.rms_residual:.2g} |')
    return rows


def coverage_rows(bag, base: ModelParameters, seeds: int, noise: float) -> list:
    """Markdown rows: how often the intervals held the truth over noise draws, and the z."""
    inside = dict.fromkeys(calibration.DEFAULT_FITTED, 0)
    squares = dict.fromkeys(calibration.DEFAULT_FITTED, 0.0)
    marginal = dict.fromkeys(calibration.DEFAULT_FITTED, 0)
    together = 0
    for seed in range(seeds):
        _, result = _fit(bag, base, noise, 1000 + seed)
        for p in result.parameters:
            true = getattr(base, p.name)
            z = math.log(p.value / true) / p.relative_error
            inside[p.name] += p.contains(true)
            marginal[p.name] += abs(z) <= 1.96
            squares[p.name] += z ** 2
        together += all(p.contains(getattr(base, p.name)) for p in result.parameters)
        print(f'coverage: draw {seed + 1} of {seeds}', file=sys.stderr)
    rows = [f'| {calibration.PARAMETER_SPECS[name].symbol} | {inside[name]} of {seeds} | '
            f'{marginal[name]} of {seeds} | {math.sqrt(squares[name] / seeds):.2f} |'
            for name in inside]
    return rows + [f'| all four at once | {together} of {seeds} | | |']


def _interval_text(result):
    return '; '.join(f'{p.symbol} {_format(p.value)} {calibration.interval_text(p)}'
                     for p in result.parameters)


def known_noise(recording, added: float):
    """Return the SensorNoise `analyze calibrate --add-sensor-noise added` assumes."""
    own = calibration.record_noise(recording)
    return calibration.SensorNoise(math.hypot(own.casing, added),
                                   math.hypot(own.baseplate, added),
                                   f'{own.source}, with the added')


def verdict_rows(directory: Path, base: ModelParameters, figures_directory=None) -> list:
    """Markdown rows: plant, bag, fitted values' errors, truth inside?, verdict, seconds.

    Each bag of VERDICT_PLANTS in directory is fitted as `analyze calibrate
    --add-sensor-noise 1e-6 --seed 0` fits it; a missing bag is recorded first, by the real
    twin or offline as the plant says.
    """
    run, profile = calibration_run()
    rows = []
    for name, differs, changes, source in VERDICT_PLANTS:
        bag = directory / name
        if not bag.exists():
            print(f'{name}: recording ({source})', file=sys.stderr)
            (record_with_twin if source == 'twin' else write_run_bag)(
                bag, run.replace(**changes), profile)
        try:
            recorded = _recording(bag)
            noisy = calibration.with_sensor_noise(recorded, SENSOR_NOISE, 0)
            result = calibration.calibrate(noisy, base,
                                           noise=known_noise(recorded, SENSOR_NOISE))
        except calibration.CalibrationError as error:
            rows.append(f'| {differs} | {source} | refused: {error} | | |')
            continue
        truth = base.replace(**changes)
        values = []
        for p in result.parameters:
            error = f'{100 * (p.value / getattr(truth, p.name) - 1):+.3g} %'
            inside = ('in' if p.contains(getattr(truth, p.name)) else
                      '**out**' if p.has_interval else
                      p.status.replace('no valid interval', 'none'))
            values.append(f'{p.symbol} {error} ({inside})')
        verdict = result.verdict
        said = ('explains' if verdict.explains else '**does not explain**') + (
            f' (x{verdict.residual_ratio:.3g} the noise, whiteness p {verdict.whiteness_p:.2g}, '
            f'held out x{verdict.held_out_ratio:.3g})')
        if verdict.conditional:
            said += '; CONDITIONAL on ' + ', '.join(
                f'{known.symbol} = {known.value:.6g} {known.unit}'
                for known in verdict.conditional)
        better = [t for t in verdict.structure if t.significant]
        if better:
            best = min(better, key=lambda t: t.rms_free)
            said += (f'; freeing {calibration.PARAMETER_SPECS[best.name].symbol} gives rms '
                     f'{best.rms_free:.2g}, {calibration.PARAMETER_SPECS[best.name].symbol} = '
                     f'{best.value:.4g}')
        print(f'{name}: {result.simulations} runs, {result.wall_time:.1f} s: {said}',
              file=sys.stderr)
        # The share of the states missing, as the fit's note on the gaps says it.
        missing = find_gaps(recorded.t).share(recorded.t.size)
        rows.append(f'| {differs} | {source}' + (f' ({100 * missing:.1f} % missing)'
                                                 if source == 'twin' else '')
                    + f' | {"; ".join(values)} | {said} | {result.wall_time:.0f} |')
        if figures_directory is not None and name in FIGURES:
            from rotor_impact_sim.studies.figures import calibration_residuals_figure
            calibration_residuals_figure(result, figures_directory / FIGURES[name],
                                         f'analyze calibrate: {differs}, {source} record, '
                                         f'{SENSOR_NOISE:g} m noise added')
    return rows


def verdict_study(directory: Path, base: ModelParameters, figures_directory=None) -> str:
    """Return the verdict study's table (verdict_rows) as Markdown."""
    return '\n'.join([
        '| plant | bag | fitted - true, and the truth in its interval? | verdict | s |',
        '|---|---|---|---|---|', *verdict_rows(directory, base, figures_directory), ''])


def _bag_of(directory, name, params, profile, duration=DURATION):
    bag = directory / name
    return bag if bag.exists() else write_run_bag(bag, params, profile, duration)


def not_identifiable_rows(directory: Path, nominal_bag: Path, base: ModelParameters) -> list:
    """Markdown rows: runs and parameter choices the data cannot answer, and what happens."""
    run, _ = calibration_run()
    rows = []
    constant = _bag_of(directory, 'constant_omega', run, ExcitationProfile('constant', 100.0),
                       duration=20.0)
    try:
        _fit(constant, base, SENSOR_NOISE, 0)
        rows.append('| omega constant 100 rad/s, 20 s | k_1, b, k_t, m_t | fitted |')
    except calibration.CalibrationError as error:
        rows.append(f'| omega constant 100 rad/s, 20 s | k_1, b, k_t, m_t | refused: {error} |')
    high = _bag_of(directory, 'ramp_above', run,
                   ExcitationProfile('ramp', 100.0, (0.0, DURATION), (70.0, 160.0)))
    _, result = _fit(high, base, SENSOR_NOISE, 0)
    rows.append(f'| ramp 70 -> 160 rad/s, 60 s (misses the lower mode) | k_1, b, k_t, m_t | '
                f'{_interval_text(result)} |')
    recording = calibration.with_sensor_noise(_recording(nominal_bag), SENSOR_NOISE, 0)
    for names in (('casing_mass', 'rotor_mass'), ('coupling_stiffness', 'contact_stiffness')):
        result = calibration.calibrate(recording, base, names)
        symbols = ', '.join(calibration.PARAMETER_SPECS[n].symbol for n in names)
        said = [f'correlation {result.correlation[0, 1]:+.6f}'] if math.isfinite(
            result.correlation[0, 1]) else []
        said += [f'{" and ".join(u.names)} not separately identified (correlation '
                 f'{u.correlation:+.6f}): {u.fixed()}' for u in result.verdict.unidentified]
        rows.append(f'| the nominal calibration run | {symbols} | {_interval_text(result)}'
                    + ''.join(f'; {text}' for text in said) + ' |')
    return rows


def study(directory: Path, twin_plants=(), coverage: int = COVERAGE_SEEDS,
          recorded: bool = False) -> str:
    """Record every plant (or, recorded: take the bags already in directory), fit; Markdown."""
    base = ModelParameters()
    run, profile = calibration_run()
    bags = {}
    for number, (plant, changes) in enumerate(PLANTS):
        params = run.replace(**changes)
        bag = directory / f'plant_{number}'
        twin = plant in twin_plants or (recorded and bag.with_suffix('.log').exists())
        if recorded:
            bags[plant] = (bag, 'twin' if twin else 'offline')
        elif twin:
            print(f'{plant}: recording with the real twin ({DURATION:g} s)', file=sys.stderr)
            bags[plant] = (record_with_twin(bag, params, profile), 'twin')
        else:
            bags[plant] = (write_run_bag(bag, params, profile), 'offline')
    header = ('| plant | bag | parameter | true | fitted | 95 % interval (all four together) | '
              'inside? | (fitted - true) / sigma |\n|---|---|---|---|---|---|---|---|')
    parts = [f'With sensor noise ({SENSOR_NOISE:g} m rms on both positions, seeded by the '
             'plant number):', '', header, *recovery_rows(bags, base, SENSOR_NOISE), '',
             'The same bags without the noise (the states exact to the integrator): the '
             'relative error of each fitted value, and the rms residual:', '',
             '| plant | bag | k_1 | b | k_t | m_t | rms residual |',
             '|---|---|---|---|---|---|---|', *exact_rows(bags, base), '']
    if coverage:
        parts += [f'Coverage: the nominal bag with {coverage} noise draws:', '',
                  '| parameter | intervals holding the truth | within 1.96 sigma | rms of '
                  '(fitted - true) / sigma |', '|---|---|---|---|',
                  *coverage_rows(bags['nominal'][0], base, coverage, SENSOR_NOISE), '']
    parts += ['What the data cannot answer:', '', '| run | fitted | result |', '|---|---|---|',
              *not_identifiable_rows(directory, bags['nominal'][0], base), '']
    return '\n'.join(parts)


def _replace_between_markers(path, text, markers=MARKERS):
    document = path.read_text(encoding='utf-8')
    begin, end = (document.index(marker) for marker in markers)
    path.write_text(document[:begin + len(markers[0])] + '\n' + text + document[end:],
                    encoding='utf-8')


def main(argv=None) -> int:
    """Run the study; print the tables (and write them into docs/calibration.md)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--twin', action='append', default=[], metavar='PLANT',
                        choices=[name for name, _ in PLANTS],
                        help='record this plant with the real twin (repeatable)')
    parser.add_argument('--coverage', type=int, default=COVERAGE_SEEDS,
                        help=f'noise draws of the coverage study ({COVERAGE_SEEDS}; 0: none)')
    parser.add_argument('--docs', type=path_argument,
                        help='write the tables into DOCS/calibration.md')
    parser.add_argument('--keep', type=path_argument, help='keep the bags in this new folder')
    parser.add_argument('--recorded', type=path_argument,
                        help='fit the bags a run with --keep left in this folder instead')
    parser.add_argument('--verdicts', type=path_argument, metavar='DIR',
                        help='only the verdict study: fit the bags of its plants in DIR, '
                        'recording those missing (the twin ones at real time)')
    args = parser.parse_args(argv)
    if args.verdicts:
        args.verdicts.mkdir(parents=True, exist_ok=True)
        text = verdict_study(args.verdicts, ModelParameters(),
                             args.docs / 'figures' if args.docs else None)
        print(text)
        if args.docs:
            _replace_between_markers(args.docs / 'calibration.md', text, VERDICT_MARKERS)
        return 0
    if args.recorded:
        text = study(args.recorded, coverage=args.coverage, recorded=True)
    elif args.keep:
        args.keep.mkdir(parents=True)
        text = study(args.keep, args.twin, args.coverage)
    else:
        with tempfile.TemporaryDirectory() as directory:
            text = study(Path(directory), args.twin, args.coverage)
    print(text)
    if args.docs:
        _replace_between_markers(args.docs / 'calibration.md', text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
