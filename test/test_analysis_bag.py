"""`analyze bag`: a run recorded by the recorder from the simulator, analysed offline.

Simulator and recorder run as separate processes over real DDS; the bag they leave is read
back through the same analysis functions as the offline sweeps.
"""

import json
import time

import numpy as np
import pytest
from rotor_impact_sim.analysis.cli import main
from rotor_impact_sim.bag import read_joint_states
from test_bag_support import recorder_arguments, start, stop, wait_for_log

pytestmark = pytest.mark.ros


def test_a_recorded_run_gives_p2p_over_time_spectrum_and_portrait(tmp_path):
    bag = tmp_path / 'run'
    recorder = start('rotor_impact_sim.recorder_node', recorder_arguments(bag),
                     tmp_path / 'recorder.log')
    simulator = None
    try:
        assert wait_for_log(tmp_path / 'recorder.log', r'recording|Recording|writing', 60)
        # The paper's case as fast as possible, at 1 kHz of simulated time, for 6 s.
        simulator = start('rotor_impact_sim.simulator_node',
                          ['--ros-args', '-p', 'real_time_factor:=0.0', '-p', 'duration:=60.0',
                           '-p', 'excitation_rise_rate:=5.0'], tmp_path / 'simulator.log')
        assert wait_for_log(tmp_path / 'simulator.log', r'running', 120)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # until 4 s of simulated time are on disk
            time.sleep(0.5)
            try:
                series = read_joint_states(bag)
            except (ValueError, OSError):  # not created or not flushed yet
                continue
            if '/casing/state' in series and series['/casing/state'].t.size > 4000:
                break
    finally:
        if simulator is not None:
            stop(simulator)
        assert stop(recorder) == 0
    out = tmp_path / 'analysis'
    assert main(['bag', str(bag), '--out', str(out), '--no-progress']) == 0
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['omega_from_baseplate'] == pytest.approx(100.0, rel=1e-3)
    assert summary['verdict'] == '1T periodic'  # the paper's Fig. 15 case, c = 6 mm
    data = np.load(out / 'bag.npz')
    assert data['casing_p2p'].size > 10 and np.all(data['casing_p2p'] > 0)
    assert (out / 'bag.png').stat().st_size > 0


def test_a_missing_bag_is_a_clear_error(tmp_path, capsys):
    assert main(['bag', str(tmp_path / 'nothing'), '--out', str(tmp_path / 'o')]) == 2
    assert 'no bag at' in capsys.readouterr().err
