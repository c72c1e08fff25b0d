"""The interface table (``mip_control/conventions/interface.py``, ``docs/interface.md``)
against the running nodes.

Every node of the project is started in one private context (the four of the loop with
``publish_markers``, ``mip run``'s director, the recorder, the scripted teleop, the PRBS
source in lockstep, the live view) and the ROS graph is asked what each publishes,
subscribes, serves and calls, with which types and QoS: the answers must be the table's,
row for row. A lockstep run of the loop then gives each node's diagnostics keys, which must
be the table's, in its order.
"""
from __future__ import annotations

import time

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import ReliabilityPolicy

from mip_control.conventions import interface
from mip_control.ros.director import Director
from mip_control.ros.doctor_probe import DoctorNode
from mip_control.ros.graph import build_nodes, run_loop
from mip_control.ros.lifecycle import RosSession
from mip_control.ros.prbs_node import PrbsNode
from mip_control.ros.qos import PROFILES, topic_qos
from mip_control.ros.recorder import BagRecorder
from mip_control.ros.teleop_node import Teleop
from mip_control.scenario import Scenario

pytestmark = pytest.mark.slow

# services every rclpy node has of its own
_OWN_SERVICE_TYPES = ('rcl_interfaces/srv/', 'type_description_interfaces/srv/')

try:                                     # tf goes out only where tf2_msgs exists
    import tf2_msgs.msg  # noqa: F401
    HAVE_TF = True
except ImportError:
    HAVE_TF = False


def _expected(node: str) -> dict[str, set]:
    pubs = {('/' + t.name, t.type) for t in interface.TOPICS
            if node in map(interface.node_name, t.publishers) and (t.name != 'tf' or HAVE_TF)}
    subs = {('/' + t.name, t.type) for t in interface.TOPICS
            if node in map(interface.node_name, t.subscribers)}
    if node == 'mip_record':
        subs = {('/' + n, typ) for n, typ in interface.RECORDED_TOPICS.items()}
    return {'publishes': pubs, 'subscribes': subs,
            'serves': {('/' + s.name, s.type) for s in interface.SERVICES if s.server == node},
            'calls': {('/' + s.name, s.type) for s in interface.SERVICES if node in s.clients}}


def _seen(probe: Node, node: str) -> dict[str, set]:
    def pairs(found, own=()):
        return {(name, types[0]) for name, types in found
                if name.lstrip('/') not in own and not types[0].startswith(_OWN_SERVICE_TYPES)}
    return {'publishes': pairs(probe.get_publisher_names_and_types_by_node(node, '/'),
                               interface.RCLPY_TOPICS),
            'subscribes': pairs(probe.get_subscriber_names_and_types_by_node(node, '/')),
            'serves': pairs(probe.get_service_names_and_types_by_node(node, '/')),
            'calls': pairs(probe.get_client_names_and_types_by_node(node, '/'))}


def _view_node(context):
    from mip_control.config import load_config
    from mip_control.ros.view_node import ViewNode
    from mip_control.view.geometry import RobotGeometry
    model = load_config('mip.yaml').model('balance_controller')
    return ViewNode({'geometry': RobotGeometry.from_model(model), 'limit': model.input_limit,
                     'unit': model.input_unit, 'host': '127.0.0.1', 'port': 0},
                    context=context)


@pytest.fixture
def every_node(ros_context, repo_root, tmp_path):
    with RosSession(context=ros_context, signals=False) as ros:
        nodes = build_nodes(repo_root / 'config' / 'mip.yaml', context=ros_context,
                            node_extra={'plant_sim': {'publish_markers': True}})
        ros.add(*nodes)
        scenario = Scenario([{'arm': True}, {'duration': 30.0}])
        ros.add(Director(scenario, context=ros_context, start_plant=True),
                BagRecorder(tmp_path / 'bag', context=ros_context),
                Teleop(scenario=scenario, context=ros_context),
                PrbsNode(context=ros_context,
                         parameter_overrides=[Parameter('lockstep', value=True)]),
                DoctorNode(context=ros_context),
                _view_node(ros_context))
        yield ros                          # the session destroys them (the bag closed)


def test_every_node_publishes_subscribes_serves_and_calls_what_the_table_says(every_node):
    ros = every_node
    probe = ros.nodes[0]
    names = [n.get_name() for n in ros.nodes]
    ours = {interface.node_name(e) for t in interface.TOPICS
            for e in t.publishers + t.subscribers} - {'RViz'}
    assert ours | {'mip_record'} == set(names)     # the table names exactly the project's nodes
    expected = {n: _expected(n) for n in names}
    deadline = time.monotonic() + 20.0
    seen = {}
    while time.monotonic() < deadline:    # until the graph shows every endpoint
        ros.executor.spin_once(timeout_sec=0.05)
        seen = {n: _seen(probe, n) for n in names}
        if seen == expected:
            break
    for n in names:
        for what in expected[n]:
            assert seen[n][what] == expected[n][what], (n, what)
    assert ('/tf', 'tf2_msgs/msg/TFMessage') in expected['plant_sim']['publishes'] or not HAVE_TF
    assert len(expected['balance_controller']['subscribes']) == 5      # not a vacuous check


def _reliability(name: str) -> str:
    return {ReliabilityPolicy.RELIABLE: 'reliable',
            ReliabilityPolicy.BEST_EFFORT: 'best_effort'}[name]


def test_every_endpoint_has_the_qos_of_its_topics_profile(every_node):
    """Reliability and depth of each node's own publishers and subscriptions (DDS does not
    tell another participant the depth), against the profile its topic's row names."""
    checked = 0
    for node in every_node.nodes:
        ends = [(p, 'publisher') for p in node.publishers]
        ends += [(s, 'subscriber') for s in node.subscriptions]
        for end, kind in ends:
            name = end.topic_name.lstrip('/')
            if name in interface.RCLPY_TOPICS:
                continue
            row = interface.topic(name)
            profile = interface.QOS[row.qos]
            if kind == 'subscriber' and row.subscriber_qos and (
                    node.get_name() != 'mip_record' or end is node.clock_listener):
                profile = interface.QOS[row.subscriber_qos]
            q = end.qos_profile
            assert _reliability(q.reliability) == profile.reliability, (name, node.get_name())
            if not (kind == 'subscriber' and node.get_name() == 'mip_record'
                    and end is not node.clock_listener):                   # deep on purpose
                assert q.depth == profile.depth, (name, node.get_name(), kind)
            checked += 1
    assert checked > 30
    assert set(PROFILES) == set(interface.QOS)
    for name, q in PROFILES.items():          # qos.py's rclpy profiles are the table's
        assert (_reliability(q.reliability), q.depth) == (interface.QOS[name].reliability,
                                                          interface.QOS[name].depth), name
    assert topic_qos('imu') is PROFILES['sensor']


def test_each_nodes_diagnostics_keys_are_the_tables(ros_context, repo_root):
    seen: dict[str, list[str]] = {}
    with RosSession(context=ros_context, signals=False) as ros:
        nodes = build_nodes(repo_root / 'config' / 'mip.yaml', context=ros_context)
        director = Director(Scenario([{'arm': True}, {'duration': 30.0}]), context=ros_context,
                            start_plant=True)
        ros.add(*nodes, director)

        def on_status(msg):
            for status in msg.status:
                seen[status.name] = [kv.key for kv in status.values]
        from diagnostic_msgs.msg import DiagnosticArray
        director.create_subscription(DiagnosticArray, 'diagnostics', on_status, 100)
        run_loop(ros, director, 2.5, wall_timeout=60)   # a status of each, once estimating
    for node in interface.LOOP_NODES:
        assert seen[f'mip_balance/{node}'] == list(interface.diagnostic_keys(node)), node
