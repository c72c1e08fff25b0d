"""Node ``mip_run``: the scripted teleop of ``mip run`` (cmd_vel, arm, pushes) and its log.

Publishes the scenario's ``cmd_vel`` at ``cmd_rate`` of sim time -- on the ground-truth
samples, so it needs no ``/clock`` -- calls ``balance_controller/arm`` and publishes
``disturbance`` at the scenario's instants, and
keeps ``ground_truth/odom``, ``odom``, ``cmd_vel`` and ``wheel_cmd`` in memory for the
summary (:meth:`Director.arrays`, the layout :func:`mip_control.analysis.metrics.summary`
reads). With ``start_plant`` the plant is expected paused (``paused: true``) and is
unpaused once both controllers subscribe to ``cmd_vel`` and the arm service is up, so
discovery does not eat the first seconds of the scenario. :meth:`take_command` hands
``cmd_vel`` over to another driver (``mip run --foxglove``: a Foxglove client).
"""
from __future__ import annotations

import os
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist, TwistStamped, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.time import Time
from sensor_msgs.msg import JointState

from mip_control.conventions import WHEEL_JOINTS, yaw_pitch
from mip_control.ros.cdr import odometry_table, read_joint_state, stamp_of
from mip_control.ros.clients import ArmRequest
from mip_control.ros.diagnostics import sibling_id, status_values
from mip_control.ros.messages import cmd_vel_message, push_message
from mip_control.ros.qos import COMMAND_QOS, SENSOR_QOS
from mip_control.ros.run_lock import conflict_message
from mip_control.ros.taps import taps_of

__all__ = ['Director']

# wall s from the director's creation (run_graph makes it before the run's nodes, so the
# wait overlaps their construction) before it unpauses its plant, so that a plant_sim of
# another run on the same domain and namespace is discovered: on loopback within 0.2 s in
# 16 tries (mip_control.ros.dds; up to 3.4 s with Fast DDS's defaults). Other mip runs on
# this host are refused at once by the run lock (mip_control.ros.run_lock); this check also
# finds a plant_sim started by hand
_DISCOVERY_GRACE = 0.3


class Director(Node):
    """Scripted teleop (cmd_vel, arm, pushes) and in-memory logger of the run."""

    def __init__(self, scenario, cmd_rate: float = 20.0, cmd_until: float = float('inf'),
                 start_plant: bool = False, subscribe: bool = True, stamped: bool = False,
                 **kwargs):
        super().__init__('mip_run', **kwargs)
        self.scenario = scenario
        self.cmd_until = cmd_until          # stop publishing cmd_vel after this sim time
        # the controllers' type (cmd_vel_stamped): one participant cannot hold both types
        self.stamped = stamped
        self.cmd_pub = self.create_publisher(TwistStamped if stamped else Twist, 'cmd_vel',
                                             COMMAND_QOS)
        self.push_pub = self.create_publisher(WrenchStamped, 'disturbance', 10)
        self.arm = ArmRequest(self)
        self.events = list(scenario.events())
        # what arrives is kept as bytes and turned into rows when the log is read (one numpy
        # view for a whole run, not a decode per message: mip_control.ros.cdr)
        self._rows = {k: [] for k in ('truth', 'estimate', 'command', 'wheel')}
        self._raw = {'truth': [], 'estimate': [], 'wheel': []}
        self.listeners = {k: [] for k in ('ground_truth/odom', 'odom', 'wheel_cmd', 'cmd_vel')}
        self._handlers = {'ground_truth/odom': (Odometry, self._on_truth, SENSOR_QOS),
                          'odom': (Odometry, self._on_estimate, COMMAND_QOS),
                          'wheel_cmd': (JointState, self._on_wheel, COMMAND_QOS)}
        if subscribe:                # as bytes, like the taps (mip_control.ros.cdr)
            for topic, (kind, callback, qos) in self._handlers.items():
                self.create_subscription(kind, topic, callback, qos, raw=True)
        # the scenario acts on the ground-truth samples (sim time, no /clock to follow): at
        # the first sample at or after each 1 / cmd_rate, before the nodes answer it
        self._tick_ns = int(round(1e9 / cmd_rate))
        self._next_tick_ns = self._tick_ns
        self.sim_time = 0.0
        self.samples = 0                    # ground-truth samples logged
        # the plant's last diagnostics values (loop latency, lockstep timeouts, ...)
        self.plant_status: dict[str, str] = {}
        self._plant_id = sibling_id(self, 'plant_sim')
        self.create_subscription(DiagnosticArray, 'diagnostics', self._on_diagnostics, 10)
        self.started = not start_plant
        self.conflict: str | None = None
        self._created = time.monotonic()
        if start_plant:
            # sim time stands still while the plant is paused: check on the wall clock
            self._plant_params = AsyncParameterClient(self, 'plant_sim')
            self._start_timer = self.create_timer(
                0.02, self._start, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _start(self):
        """Unpause the plant once both controllers hear cmd_vel and the arm service is up,
        and no other robot's plant_sim is on this domain and namespace."""
        if self.started:
            return
        ns = self.get_namespace()
        plants = sum(1 for name, node_ns in self.get_node_names_and_namespaces()
                     if name == 'plant_sim' and node_ns == ns)
        if plants > 1:
            self.conflict = conflict_message(ns, os.environ.get('ROS_DOMAIN_ID', '0'))
            self.destroy_timer(self._start_timer)
            return
        if time.monotonic() - self._created < _DISCOVERY_GRACE:
            return                       # give another robot's nodes time to be discovered
        if (self.count_subscribers('cmd_vel') >= 2 and self.arm.client.service_is_ready()
                and self._plant_params.services_are_ready()):
            self._plant_params.set_parameters([Parameter('paused', value=False)])
            self.started = True
            self.destroy_timer(self._start_timer)

    def attach(self, nodes) -> None:
        """Log from the taps of ``nodes`` in this process instead of subscribing (made with
        ``subscribe=False``; :mod:`mip_control.ros.taps`): the same messages, no DDS."""
        found = set()
        for node in nodes:
            for topic, tap in taps_of(node).items():
                if topic in self._handlers:
                    tap.listeners.append(self._handlers[topic][1])
                    found.add(topic)
        missing = sorted(set(self._handlers) - found)
        if missing:
            raise ValueError(f'no tap for {missing} on the nodes given')

    @property
    def log(self) -> dict[str, list[tuple]]:
        """Rows so far: ``truth`` and ``estimate`` ``(t, v, phi, delta, yaw_rate, X, Y)``,
        ``command`` ``(t, v, w)``, ``wheel`` ``(t, left, right)``."""
        for key in ('truth', 'estimate'):
            raws = self._raw[key]
            if raws:
                stamp, f = odometry_table(raws)
                delta, phi = yaw_pitch(f[:, 2], f[:, 3], f[:, 4], f[:, 5])
                self._rows[key].extend(zip((stamp * 1e-9).tolist(), f[:, 6].tolist(),
                                           phi.tolist(), delta.tolist(), f[:, 8].tolist(),
                                           f[:, 0].tolist(), f[:, 1].tolist()))
                raws.clear()
        raws = self._raw['wheel']
        for raw in raws:
            msg = read_joint_state(raw)
            eff = dict(zip(msg.name, msg.effort))
            self._rows['wheel'].append((msg.stamp_ns * 1e-9, eff.get(WHEEL_JOINTS[0], np.nan),
                                        eff.get(WHEEL_JOINTS[1], np.nan)))
        raws.clear()
        return self._rows

    def listen(self, callbacks) -> None:
        """Hand every message of these topics (``{topic: callback(msg)}``, topics of
        :attr:`listeners`) to ``callback`` too: one subscription serves both (the live view
        of ``mip run --foxglove``). ``ground_truth/odom``, ``odom`` and ``wheel_cmd`` come as
        CDR bytes (:mod:`mip_control.ros.cdr`), ``cmd_vel`` as the Twist this node
        publishes."""
        for topic, callback in callbacks.items():
            self.listeners[topic].append(callback)

    def _tell(self, topic, msg):
        for callback in self.listeners[topic]:
            callback(msg)

    def _on_truth(self, msg):
        if not self.started:
            return                       # ours is paused at t = 0: not yet a run to log
        t_ns = stamp_of(msg)
        self.sim_time = t_ns * 1e-9
        self.samples += 1
        self._raw['truth'].append(msg)
        self._tell('ground_truth/odom', msg)
        due = t_ns >= self._next_tick_ns
        if due or t_ns < self._next_tick_ns - self._tick_ns:  # (or time started over)
            self._next_tick_ns = (t_ns // self._tick_ns + 1) * self._tick_ns
        if due:
            self._tick(t_ns * 1e-9)

    def _on_diagnostics(self, msg):
        values = status_values(msg, 'plant_sim', self._plant_id)
        if values is not None:
            self.plant_status = values

    def _on_estimate(self, msg):
        self._raw['estimate'].append(msg)
        self._tell('odom', msg)

    def _on_wheel(self, raw):
        self._raw['wheel'].append(raw)
        self._tell('wheel_cmd', raw)

    def _publish_cmd_vel(self, t, v, w):
        stamp = Time(nanoseconds=round(t * 1e9)).to_msg() if self.stamped else None
        msg = cmd_vel_message(v, w, stamp)          # stamped with the sample's sim time
        self.cmd_pub.publish(msg)
        self._rows['command'].append((t, v, w))
        self._tell('cmd_vel', msg)

    def _tick(self, t: float):
        while self.events and self.events[0].start <= t:
            ev = self.events[0]
            if ev.arm is not None:
                if not self.arm.poll(ev.arm):
                    break
            if ev.push is not None:
                self.push_pub.publish(push_message(Time(nanoseconds=round(t * 1e9)).to_msg(),
                                                   ev.push))
            self.events.pop(0)
        if t >= self.cmd_until:
            return
        self._publish_cmd_vel(t, *self.scenario.command(t))

    def take_command(self, speed: float, yaw_rate: float) -> None:
        """Another driver's ``cmd_vel`` (the live view's client): the scenario's commands
        stop for good (its arming and pushes go on); this one is published once and logged."""
        self.cmd_until = -float('inf')
        self._publish_cmd_vel(self.sim_time, speed, yaw_rate)

    def arrays(self):
        """The logs as dicts of numpy arrays (keys as :func:`metrics.summary`)."""
        def cols(rows, names):
            a = np.asarray(rows, float).reshape(-1, len(names))
            return {n: a[:, i] for i, n in enumerate(names)}
        odom = ('t', 'v', 'phi', 'delta', 'yaw_rate', 'X', 'Y')
        return (cols(self.log['truth'], odom), cols(self.log['estimate'], odom),
                cols(self.log['command'], ('t', 'v', 'w')),
                cols(self.log['wheel'], ('t', 'left', 'right')))
