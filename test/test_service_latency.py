"""Every node answers its services while the twin runs at 1 kHz (real DDS, real processes).

A node that takes its topics' messages through the executor can leave a service request behind
them for seconds: rclpy serves the handlers of one wait in a fixed order, services last. The
recorder and the Foxglove relay take their topics themselves (raw_messages); this holds that
every node's parameter services answer promptly beside 1-kHz traffic.
"""

import time

import numpy as np
import pytest
from rcl_interfaces.srv import GetParameters, ListParameters
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rotor_impact_sim.core.processes import start_node, stop_node
from sensor_msgs.msg import JointState

NAMESPACE = '/service_latency'
NODES = {'simulator': ('rotor_impact_sim.nodes.simulator', {}),
         'controller': ('rotor_impact_sim.nodes.controller', {}),
         'recorder': ('rotor_impact_sim.nodes.recorder', {}),
         'foxglove_relay': ('rotor_impact_sim.nodes.foxglove_relay', {'port': 0})}
REQUESTS = 40  # per node and service
# The bound asked of every node: 100 ms at the 99th percentile. Before the topics were taken
# by the loop, the recorder answered in 1.5-38 s.
P99_LIMIT = 0.1
START_TIMEOUT = 120.0  # s; a first start compiles the model


def _round_trip(executor, client, request, timeout=10.0):
    started = time.monotonic()
    future = client.call_async(request)
    executor.spin_until_future_complete(future, timeout_sec=timeout)
    assert future.done(), f'{client.srv_name}: no answer within {timeout:g} s'
    return time.monotonic() - started


@pytest.fixture
def running_twin(tmp_path):
    processes = {}
    for name, (module, parameters) in NODES.items():
        if name == 'recorder':
            parameters = {'output': str(tmp_path / 'bag')}
        processes[name] = start_node(module, parameters, namespace=NAMESPACE)
    yield processes
    for process in reversed(list(processes.values())):
        stop_node(process)


def test_every_node_answers_its_parameter_services_within_100_ms_beside_1_khz(running_twin):
    rclpy.init()
    try:
        probe = Node('service_latency_probe')
        executor = SingleThreadedExecutor()
        executor.add_node(probe)
        casing = []
        probe.create_subscription(JointState, f'{NAMESPACE}/casing/state',
                                  lambda message: casing.append(1), 10)
        clients = {}
        for name in NODES:
            for kind, service in (('list_parameters', ListParameters),
                                  ('get_parameters', GetParameters)):
                clients[name, kind] = probe.create_client(service,
                                                          f'{NAMESPACE}/{name}/{kind}')
        deadline = time.monotonic() + START_TIMEOUT
        while (len(casing) < 2000
               or not all(client.service_is_ready() for client in clients.values())):
            for name, process in running_twin.items():
                assert process.poll() is None, f'{name} ended: {process.stderr.read()}'
            assert time.monotonic() < deadline, 'the twin did not start'
            executor.spin_once(timeout_sec=0.05)
        times = {}
        for _ in range(REQUESTS):
            for (name, kind), client in clients.items():
                request = (ListParameters.Request() if kind == 'list_parameters'
                           else GetParameters.Request(names=['use_sim_time']))
                times.setdefault(name, []).append(
                    _round_trip(executor, client, request))
        report = {name: (float(np.percentile(values, 50)), float(np.percentile(values, 99)),
                         max(values)) for name, values in times.items()}
        print({name: [f'{value * 1e3:.1f} ms' for value in values]
               for name, values in report.items()})
        counted = len(casing)
        for _ in range(20):
            executor.spin_once(timeout_sec=0.05)
        assert len(casing) > counted, 'the states stopped flowing: not a test at 1 kHz'
        slow = {name: f'p99 {p99 * 1e3:.0f} ms' for name, (_, p99, _) in report.items()
                if p99 > P99_LIMIT}
        assert not slow, f'parameter services slower than {P99_LIMIT * 1e3:.0f} ms: {slow}'
    finally:
        rclpy.try_shutdown()
