"""The live view: a Foxglove WebSocket server with the robot's scene and signals (no rclpy).

:class:`FoxgloveView` owns a ``foxglove-sdk`` server (protocol ``foxglove.sdk.v1``, which
the SDK's authors define as ``foxglove.websocket.v1`` under a new name) and these
channels (:data:`CHANNELS`):

============  ==========================  ================================================
``/scene``    foxglove.SceneUpdate        body, wheels, the estimate's twin, ground grid
``/tf``       foxglove.FrameTransforms    odom -> base_link -> wheels, odom ->
                                          base_link_estimate
``/signals``  JSON (schema                ``truth`` and ``estimate`` (pitch, speed,
              ``mip_balance.Signals``)    yaw_rate, yaw, x, y), ``cmd_vel`` (speed,
                                          yaw_rate as sent; effective_speed,
                                          effective_yaw_rate as the controllers obey
                                          them, zero after their cmd_vel_timeout),
                                          ``wheel_cmd`` (left, right, limit,
                                          limit_negative, unit), ``safety`` (state,
                                          reason, armed 0/1): the latest of each
============  ==========================  ================================================

A ground-truth sample drives both: at most ``scene_rate`` transforms and ``signal_rate``
signal messages per wall second go out, stamped (log time) with the sample's sim time,
and only to channels someone subscribes to: each message costs the loop tens of
microseconds, and a lockstep run makes 600 samples a second, so the ROS side asks
:meth:`FoxgloveView.wants` before it converts anything. A client may publish
``geometry_msgs/Twist`` as JSON on ``cmd_vel`` (what Foxglove's Teleop panel sends):
each message is handed once to ``on_cmd_vel(speed, yaw_rate)``, so the controllers'
``cmd_vel`` watchdog and limits apply as to any other publisher. Anything else a client
sends is answered with a status message and otherwise ignored. With ``call_service`` the
server offers the services of :data:`SERVICES` (JSON requests, as Foxglove's Service
Call panel sends them).

The server calls the listener and the service handlers from its own threads:
``on_cmd_vel`` and ``call_service`` must be safe to call from there.
"""
from __future__ import annotations

import ipaddress
import json
import math
import time
from typing import Any, Callable

import foxglove
from foxglove import Channel, MessageSchema, Schema, Service, ServiceSchema, StatusLevel
from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel
from foxglove.websocket import Capability, ServerListener

from mip_control.view.geometry import RobotGeometry, base_pose, wheel_joint_angles, wheel_poses
from mip_control.view.scene import frame_transforms, scene_update

__all__ = ['CHANNELS', 'SERVICES', 'TWIST_SCHEMAS', 'ClientInputError', 'parse_twist',
           'is_loopback', 'Odom', 'FoxgloveView']

TWIST_SCHEMAS = ('geometry_msgs/Twist', 'geometry_msgs/msg/Twist')
_CMD_VEL_TOPICS = ('cmd_vel', '/cmd_vel')
_SCENE_REFRESH = 1.0          # wall s between repeats of the (static) scene entities


def _object(**properties: str) -> dict:
    return {'type': 'object', 'properties': {k: {'type': t} for k, t in properties.items()}}


_ODOM = ('pitch', 'speed', 'yaw_rate', 'yaw', 'x', 'y')
_SIGNALS = {'truth': dict.fromkeys(_ODOM, 'number'), 'estimate': dict.fromkeys(_ODOM, 'number'),
            'cmd_vel': {'speed': 'number', 'yaw_rate': 'number', 'effective_speed': 'number',
                        'effective_yaw_rate': 'number'},
            'wheel_cmd': {'left': 'number', 'right': 'number', 'limit': 'number',
                          'limit_negative': 'number', 'unit': 'string'},
            'safety': {'state': 'string', 'reason': 'string', 'armed': 'number'}}
#: Topic -> schema name or JSON schema of every channel the server advertises.
CHANNELS: dict[str, Any] = {
    '/scene': 'foxglove.SceneUpdate',
    '/tf': 'foxglove.FrameTransforms',
    '/signals': {'title': 'mip_balance.Signals', 'type': 'object',
                 'properties': {k: _object(**v) for k, v in _SIGNALS.items()}},
}
#: ``(X, Y, yaw, pitch, speed, yaw_rate)`` of an odometry (m, rad, m/s, rad/s).
Odom = tuple[float, float, float, float, float, float]

_RESPONSE = _object(success='boolean', message='string')
#: Foxglove service -> (ROS service type, JSON schema of the request).
SERVICES: dict[str, tuple[str, dict]] = {
    'balance_controller/arm': ('std_srvs/srv/SetBool', _object(data='boolean')),
    'plant_sim/reset': ('std_srvs/srv/Trigger', _object()),
}


class ClientInputError(ValueError):
    """A client's message or request the view cannot use (the text says why)."""


def parse_twist(data: bytes) -> tuple[float, float]:
    """``(linear.x, angular.z)`` of a JSON ``geometry_msgs/Twist``.

    Missing fields are 0, as in a ROS message; anything else (not JSON, not an object,
    not numbers, not finite) raises :class:`ClientInputError`.
    """
    try:
        msg = json.loads(bytes(data).decode('utf-8'))
    except (UnicodeDecodeError, ValueError):
        raise ClientInputError('cmd_vel: not a JSON message') from None
    if not isinstance(msg, dict):
        raise ClientInputError('cmd_vel: a Twist must be a JSON object')
    out = []
    for group, axis in (('linear', 'x'), ('angular', 'z')):
        part = msg.get(group, {})
        value = part.get(axis, 0.0) if isinstance(part, dict) else None
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise ClientInputError(f'cmd_vel: {group}.{axis} must be a finite number, '
                                   f'got {value!r}')
        out.append(float(value))
    return out[0], out[1]


def _service_request(name: str, payload: bytes) -> dict:
    try:
        request = json.loads(bytes(payload).decode('utf-8') or '{}')
    except (UnicodeDecodeError, ValueError):
        raise ClientInputError(f'{name}: the request is not JSON') from None
    if not isinstance(request, dict):
        raise ClientInputError(f'{name}: the request must be a JSON object')
    if SERVICES[name][0].endswith('SetBool') and not isinstance(request.get('data'), bool):
        raise ClientInputError(f'{name}: the request needs "data": true or false')
    return request


def is_loopback(host: str) -> bool:
    """Whether ``host`` only listens on this machine (``localhost``, 127.0.0.0/8, ::1)."""
    if host == 'localhost':
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class _Listener(ServerListener):
    """The server's callbacks (its threads) handed to the view."""

    def __init__(self, view: 'FoxgloveView'):
        self.view = view

    def on_subscribe(self, client, channel) -> None:
        if channel.topic == '/scene':
            self.view._scene_due = True

    def on_client_advertise(self, client, channel) -> None:
        self.view._client_channels[(client.id, channel.id)] = channel

    def on_client_unadvertise(self, client, client_channel_id: int) -> None:
        self.view._client_channels.pop((client.id, client_channel_id), None)

    def on_message_data(self, client, client_channel_id: int, data: bytes) -> None:
        self.view._on_client_message(client.id, client_channel_id, data)


class FoxgloveView:
    """The live view's server and channels (module docstring).

    Parameters
    ----------
    geometry : RobotGeometry
        What the scene draws.
    limit : float
        Actuator limit drawn beside the wheel efforts (``actuator.limit``).
    unit : str
        Its unit (``model.input_unit``).
    host, port : str, int
        Where to listen (port 0: any free port, see :attr:`port`).
    scene_rate : float
        Most ``/tf`` messages per wall second.
    signal_rate : float
        Most ``/signals`` messages per wall second.
    on_cmd_vel : callable, optional
        ``on_cmd_vel(speed, yaw_rate)`` for each client ``cmd_vel``; without it clients
        cannot publish.
    call_service : callable, optional
        ``call_service(name, request) -> {'success': bool, 'message': str}`` for the
        services of :data:`SERVICES` (blocking is fine: the server's thread waits).
    """

    def __init__(self, geometry: RobotGeometry, *, limit: float, unit: str = '',
                 host: str = '127.0.0.1', port: int = 8765, scene_rate: float = 30.0,
                 signal_rate: float = 60.0,
                 on_cmd_vel: Callable[[float, float], None] | None = None,
                 call_service: Callable[[str, dict], dict] | None = None,
                 clock: Callable[[], float] = time.monotonic):
        self.geometry = geometry
        self.limit, self.unit, self.host = float(limit), unit, host
        self._on_cmd_vel, self._call_service, self._clock = on_cmd_vel, call_service, clock
        self._scene_period, self._signal_period = 1.0 / scene_rate, 1.0 / signal_rate
        self._client_channels: dict[tuple[int, int], Any] = {}
        self._scene_due = True
        self._last_tf = self._last_scene = self._last_signals = -math.inf
        self._travel = None           # (t_ns, distance, speed, yaw, unwrapped yaw)
        self.client_commands = 0      # cmd_vel messages forwarded
        self.context = foxglove.Context()
        capabilities = []
        if on_cmd_vel is not None:
            capabilities.append(Capability.ClientPublish)
        services = None
        if call_service is not None:
            capabilities.append(Capability.Services)
            services = [self._service(n) for n in SERVICES]
        self.server = foxglove.start_server(
            name='mip_balance', host=host, port=port, capabilities=capabilities,
            server_listener=_Listener(self), supported_encodings=['json'], services=services,
            context=self.context)
        self._scene = SceneUpdateChannel('/scene', context=self.context)
        self._tf = FrameTransformsChannel('/tf', context=self.context)
        self._signals = Channel('/signals', schema=CHANNELS['/signals'], context=self.context)

    # -- server --------------------------------------------------------------------------
    @property
    def port(self) -> int:
        """The port the server listens on."""
        return self.server.port

    @property
    def url(self) -> str:
        """``ws://host:port`` for Foxglove's "Open connection"."""
        return f'ws://{self.host}:{self.port}'

    def close(self) -> None:
        """Stop the server (clients are disconnected)."""
        self.server.stop()

    def _status(self, text: str) -> None:
        self.server.publish_status(text, StatusLevel.Warning)

    def _on_client_message(self, client_id: int, channel_id: int, data: bytes) -> None:
        channel = self._client_channels.get((client_id, channel_id))
        try:
            if (channel is None or channel.topic not in _CMD_VEL_TOPICS
                    or self._on_cmd_vel is None):
                topic = 'an unadvertised channel' if channel is None else repr(channel.topic)
                raise ClientInputError(f'{topic}: this server only takes cmd_vel')
            if channel.schema_name not in TWIST_SCHEMAS or channel.encoding != 'json':
                raise ClientInputError(
                    f'cmd_vel: expected {TWIST_SCHEMAS[0]} as json, got '
                    f'{channel.schema_name!r} as {channel.encoding!r}')
            speed, yaw_rate = parse_twist(data)
        except ClientInputError as exc:
            return self._status(str(exc))
        self.client_commands += 1
        self._on_cmd_vel(speed, yaw_rate)

    def _service(self, name: str) -> Service:
        ros_type, request_schema = SERVICES[name]

        def schema(suffix, body):
            return MessageSchema(encoding='json', schema=Schema(
                name=f'{ros_type}_{suffix}', encoding='jsonschema',
                data=json.dumps(body).encode()))

        def handle(request) -> bytes:
            try:
                body = _service_request(name, request.payload)
            except ClientInputError as exc:
                self._status(str(exc))
                raise
            return json.dumps(self._call_service(name, body)).encode()

        return Service(name, schema=ServiceSchema(
            ros_type, request=schema('Request', request_schema),
            response=schema('Response', _RESPONSE)), handler=handle)

    # -- data ----------------------------------------------------------------------------
    def wants(self) -> bool:
        """Whether a ground-truth sample now would be used (a subscriber, and the scene's
        transforms or the signals due): ask before converting messages."""
        now = self._clock()
        return ((now - self._last_tf >= self._scene_period
                 and (self._tf.has_sinks() or self._scene.has_sinks()))
                or (now - self._last_signals >= self._signal_period
                    and self._signals.has_sinks()))

    def _roll(self, t_ns: int, speed: float, yaw: float) -> tuple[float, float]:
        """Distance rolled (trapezoidal in the speed) and unwrapped yaw, for the wheels;
        re-anchored after a gap of more than 0.25 s (the samples come as :meth:`wants`)."""
        if self._travel is None or not 0 <= t_ns - self._travel[0] <= 250_000_000:
            last = (0.0, 0.0) if self._travel is None else self._travel[1::3]
            self._travel = (t_ns, last[0], speed, yaw, last[1])
        t0, distance, v0, yaw0, turned = self._travel
        distance += 0.5 * (speed + v0) * (t_ns - t0) * 1e-9
        turned += math.remainder(yaw - yaw0, 2 * math.pi)
        self._travel = (t_ns, distance, speed, yaw, turned)
        return distance, turned

    def update(self, t_ns: int, truth: Odom, estimate: Odom | None = None,
               command: tuple[float, ...] | None = None,
               wheel: tuple[float, float] | None = None,
               safety: tuple[str, str] | None = None) -> None:
        """A ground-truth sample with the latest estimate, ``cmd_vel`` (speed, yaw rate
        as sent, then optionally as obeyed: effective speed, effective yaw rate),
        ``wheel_cmd`` (left, right) and safety state (state, reason) seen by then: the
        transforms at most ``scene_rate``, the signals at most ``signal_rate``."""
        X, Y, yaw, pitch, speed, _ = truth
        distance, turned = self._roll(t_ns, speed, yaw)
        now, g = self._clock(), self.geometry
        if now - self._last_signals >= self._signal_period and self._signals.has_sinks():
            self._last_signals = now
            self._signals.log(self._signal_message(truth, estimate, command, wheel, safety),
                              log_time=int(t_ns))
        if now - self._last_tf < self._scene_period:
            return
        self._last_tf = now
        if self._scene.has_sinks() and (self._scene_due or now - self._last_scene
                                        > _SCENE_REFRESH):
            self._scene_due, self._last_scene = False, now
            self._scene.log(scene_update(g), log_time=int(t_ns))
        if self._tf.has_sinks():
            joints = wheel_joint_angles(g, distance, turned, pitch)
            twin = None if estimate is None else base_pose(g, *estimate[:4])
            self._tf.log(frame_transforms(t_ns, base_pose(g, X, Y, yaw, pitch),
                                          wheel_poses(g, *joints.values()), twin),
                         log_time=int(t_ns))

    def _signal_message(self, truth, estimate, command, wheel, safety) -> dict:
        def odom(o):
            X, Y, yaw, pitch, speed, yaw_rate = o
            return {'pitch': pitch, 'speed': speed, 'yaw_rate': yaw_rate, 'yaw': yaw,
                    'x': X, 'y': Y}
        out = {'truth': odom(truth)}
        if estimate is not None:
            out['estimate'] = odom(estimate)
        if command is not None:
            effective = command[2:4] if len(command) >= 4 else command[:2]
            out['cmd_vel'] = {'speed': command[0], 'yaw_rate': command[1],
                              'effective_speed': effective[0],
                              'effective_yaw_rate': effective[1]}
        if wheel is not None:
            out['wheel_cmd'] = {'left': wheel[0], 'right': wheel[1], 'limit': self.limit,
                                'limit_negative': -self.limit, 'unit': self.unit}
        if safety is not None:
            out['safety'] = {'state': safety[0], 'reason': safety[1],
                             'armed': float(safety[0] == 'armed')}
        return out
