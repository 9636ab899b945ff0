"""`analyze bag`: a run recorded by the recorder from the simulator, analysed offline.

Simulator and recorder run as separate processes over real DDS; the bag they leave is read
back through the same analysis functions as the offline sweeps.
"""

import json
import re

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rotor_impact_sim.bag import read_joint_states
from rotor_impact_sim.studies.cli import main
from std_srvs.srv import SetBool
from test_bag_support import recorder_arguments, start, stop, wait_for_log

pytestmark = pytest.mark.ros
START_TIMEOUT = 60.0  # s for a process to start and discover the others (a loaded machine)
# s for the simulator to load its compiled model: the first start after an install compiles
# it, over a minute on a busy machine. Its ~/pause is advertised before, and answered after.
MODEL_READY_TIMEOUT = 600.0
STATES = 10_000  # per topic: 10 s of simulated time at 1 kHz
# A namespace of the test's own: a node another test run left behind in this ROS domain (its
# lock released when that run ended) must not publish into this recording or take the resume.
NAMESPACE = 'analysis_bag_test'
REMAP = ['-r', f'__ns:=/{NAMESPACE}']


def resume_simulator(timeout):
    """Call the simulator's ~/pause with false, from a node in a context of its own."""
    context = Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('analysis_bag_test', context=context)
        client = node.create_client(SetBool, f'/{NAMESPACE}/simulator/pause')
        assert client.wait_for_service(timeout_sec=timeout)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        future = client.call_async(SetBool.Request(data=False))
        executor.spin_until_future_complete(future, timeout_sec=timeout)
        assert future.done() and future.result().success, future.result()
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_a_recorded_run_gives_p2p_over_time_spectrum_and_portrait(tmp_path):
    bag = tmp_path / 'run'
    recorder = start('rotor_impact_sim.nodes.recorder',
                     recorder_arguments(bag, queue_depth=STATES + 1000) + REMAP,
                     tmp_path / 'recorder.log')
    simulator = None
    try:
        assert wait_for_log(tmp_path / 'recorder.log', r'recording|Recording|writing', 60)
        # The paper's case at real time, 1 kHz, for 10 s (as fast as possible, 4 x 30 000
        # states a second, is more than a recorder is built for): it starts paused and runs
        # once the recorder has subscribed (as rotor-impact-twin does), so that the bag holds
        # the run from t = 0.
        simulator = start('rotor_impact_sim.nodes.simulator',
                          ['--ros-args', '-p', 'real_time_factor:=1.0', '-p', 'duration:=10.0',
                           '-p', 'excitation_rise_rate:=5.0', '-p', 'start_paused:=true']
                          + REMAP,
                          tmp_path / 'simulator.log')
        for topic in (f'/{NAMESPACE}/casing/state', f'/{NAMESPACE}/baseplate/state'):
            assert wait_for_log(tmp_path / 'recorder.log', f'recording {topic}', START_TIMEOUT), \
                (tmp_path / 'recorder.log').read_text()
        # Resumed once it says it waits, as rotor-impact-twin does (on its 'paused' report).
        assert wait_for_log(tmp_path / 'simulator.log', 'paused until ~/pause is called',
                            MODEL_READY_TIMEOUT), (tmp_path / 'simulator.log').read_text()
        resume_simulator(START_TIMEOUT)
        assert simulator.wait(timeout=120) == 0, (tmp_path / 'simulator.log').read_text()
    finally:
        if simulator is not None:
            stop(simulator)
        assert stop(recorder) == 0
    # Every state the simulator published is in the bag (a loaded machine may skip ticks).
    published, skipped = (int(n) for n in re.findall(
        r'\((\d+) ticks published, (\d+) skipped', (tmp_path / 'simulator.log').read_text())[-1])
    assert read_joint_states(bag)[f'/{NAMESPACE}/casing/state'].t.size == published
    out = tmp_path / 'analysis'
    assert main(['bag', str(bag), '--namespace', NAMESPACE, '--out', str(out),
                 '--no-progress']) == 0
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['omega_from_baseplate'] == pytest.approx(100.0, rel=1e-3)
    # The paper's Fig. 15 case, c = 6 mm; skipped ticks are gaps, which may leave too few
    # section points for a verdict, but never a different one.
    assert summary['verdict'] == '1T periodic' or (
        skipped and summary['verdict'].startswith('unknown')), summary['verdict']
    data = np.load(out / 'bag.npz')
    # Windows holding a gap (skipped ticks) are NaN; the others are read.
    read = np.isfinite(data['casing_p2p'])
    assert data['casing_p2p'].size > 10 and np.all(data['casing_p2p'][read] > 0)
    assert summary['missing_states'] <= STATES - published  # ticks lost before the first
    if skipped == 0:
        assert np.all(read)
    assert (out / 'bag.png').stat().st_size > 0


def test_a_missing_bag_is_a_clear_error(tmp_path, capsys):
    assert main(['bag', str(tmp_path / 'nothing'), '--out', str(tmp_path / 'o')]) == 2
    assert 'no bag at' in capsys.readouterr().err
