"""The Foxglove layout of the live view, built with ``foxglove.layouts`` (no rclpy).

Left: the 3D panel (``/scene`` and ``/tf``, following ``base_link``). Right: plots of
``/signals``: pitch
(true and estimated), speed and yaw rate (true, estimated, commanded as sent and as the
controllers obey it: zero after their ``cmd_vel_timeout``), the wheel efforts
with the limit, the safety state; under them the Teleop panel (``cmd_vel`` at 10 Hz, so
the controllers' 0.5 s watchdog never stops a held button) and buttons for arm, disarm
and reset. The repository keeps the result as ``config/foxglove_layout.json``
(``mip view --layout config/foxglove_layout.json``; a test checks they agree).
"""
from __future__ import annotations

import json

import foxglove.layouts as fl

__all__ = ['layout', 'layout_json']

_TRUE, _ESTIMATE, _COMMAND = '#1f77b4', '#ff7f0e', '#222222'


def _series(field: str, label: str, color: str, **kw) -> fl.PlotSeries:
    return fl.PlotSeries(value=f'/signals.{field}', label=label, color=color, **kw)


def _plot(title: str, *series: fl.PlotSeries) -> fl.SplitItem:
    return fl.SplitItem(content=fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=list(series), show_legend=True, legend_display='floating', is_synced=True)))


def _button(title: str, service: str, payload: str, color: str) -> fl.SplitItem:
    return fl.SplitItem(content=fl.ServiceCallPanel(title=title, config=fl.ServiceCallConfig(
        service_name=service, request_payload=payload, button_text=title,
        button_color=color, editing_mode=False, timeout_seconds=5.0)))


def layout() -> fl.Layout:
    """The live view's layout (module docstring)."""
    three_d = fl.ThreeDeePanel(title='robot', config=fl.ThreeDeeConfig(
        follow_tf='base_link', follow_mode='follow-position', fixed_frame='odom',
        topics={'/scene': fl.BaseRendererSceneUpdateTopicSettings(visible=True)}))
    plots = [
        _plot('pitch (rad)', _series('truth.pitch', 'true', _TRUE),
              _series('estimate.pitch', 'estimate', _ESTIMATE, line_style='dashed')),
        _plot('speed (m/s)', _series('truth.speed', 'true', _TRUE),
              _series('estimate.speed', 'estimate', _ESTIMATE, line_style='dashed'),
              _series('cmd_vel.speed', 'cmd_vel sent', _COMMAND, line_style='dotted',
                      line_interpolation='step'),
              _series('cmd_vel.effective_speed', 'cmd_vel obeyed', _COMMAND,
                      line_interpolation='step')),
        _plot('yaw rate (rad/s)', _series('truth.yaw_rate', 'true', _TRUE),
              _series('estimate.yaw_rate', 'estimate', _ESTIMATE, line_style='dashed'),
              _series('cmd_vel.yaw_rate', 'cmd_vel sent', _COMMAND, line_style='dotted',
                      line_interpolation='step'),
              _series('cmd_vel.effective_yaw_rate', 'cmd_vel obeyed', _COMMAND,
                      line_interpolation='step')),
        _plot('wheel_cmd', _series('wheel_cmd.left', 'left', '#2ca02c'),
              _series('wheel_cmd.right', 'right', '#d62728'),
              _series('wheel_cmd.limit', 'limit', _COMMAND, line_style='dotted'),
              _series('wheel_cmd.limit_negative', '-limit', _COMMAND, line_style='dotted')),
        fl.SplitItem(proportion=0.5, content=fl.StateTransitionsPanel(
            title='safety', config=fl.StateTransitionsConfig(paths=[
                fl.StateTransitionsSeries(value='/signals.safety.state',
                                          label='balance_controller')]))),
    ]
    teleop = fl.TeleopPanel(title='drive', config=fl.TeleopConfig(
        topic='/cmd_vel', publish_rate=10.0,
        up_button=fl.TeleopButton(field='linear-x', value=0.5),
        down_button=fl.TeleopButton(field='linear-x', value=-0.5),
        left_button=fl.TeleopButton(field='angular-z', value=1.0),
        right_button=fl.TeleopButton(field='angular-z', value=-1.0),
        stop_button=fl.TeleopButton(field='linear-x', value=0.0),
        auto_send_stop_on_release=True))
    buttons = fl.SplitContainer(direction='column', items=[
        _button('arm', 'balance_controller/arm', '{"data": true}', '#2ca02c'),
        _button('disarm', 'balance_controller/arm', '{"data": false}', '#d62728'),
        _button('reset', 'plant_sim/reset', '{}', '#7f7f7f')])
    controls = fl.SplitContainer(direction='row', items=[
        fl.SplitItem(proportion=2, content=teleop), fl.SplitItem(content=buttons)])
    right = fl.SplitContainer(direction='column', items=[
        *plots, fl.SplitItem(proportion=1.5, content=controls)])
    return fl.Layout(content=fl.SplitContainer(direction='row', items=[
        fl.SplitItem(proportion=3, content=three_d), fl.SplitItem(proportion=2, content=right)]))


def layout_json() -> str:
    """:func:`layout` as the indented JSON of the repository's file (newline-terminated)."""
    return json.dumps(json.loads(layout().to_json()), indent=2) + '\n'
