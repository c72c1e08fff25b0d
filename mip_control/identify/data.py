"""Identification experiments from bags: wheel_cmd (volts) and joint_states (no rclpy).

``wheel_cmd`` (JointState ``effort``, volts) and ``joint_states`` (JointState
``position``, wheel angle relative to the chassis, rad), as ``docs/interface.md`` lays them out; the
command is held (zero-order hold) from its ``header.stamp`` to each ``joint_states``
stamp.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from mip_control.bags import reader

__all__ = ['EXPERIMENT_TOPICS', 'load_experiment', 'load_rig_record']

EXPERIMENT_TOPICS = ('wheel_cmd', 'joint_states', 'clock')


def _dedupe(times: np.ndarray) -> np.ndarray:
    """Indices of the first message of each distinct stamp, in time order."""
    order = np.argsort(times, kind='stable')
    keep = np.ones(order.size, bool)
    keep[1:] = np.diff(times[order]) > 0
    return order[keep]


def load_experiment(bag_path: str | Path, *, namespace: str = '', input: str = 'command',
                    command_timeout: float | None = None):
    """Read an identification experiment from a bag.

    Parameters
    ----------
    bag_path : str or Path
        rosbag2 directory with ``wheel_cmd`` and ``joint_states``.
    namespace : str
        Robot namespace of the topics.
    input : {'command', 'applied'}
        ``'command'``: ``wheel_cmd`` efforts held (zero-order hold) from their
        ``header.stamp`` to each ``joint_states`` stamp (0 before the first command).
        ``'applied'``: the efforts plant_sim reports in ``joint_states`` (the input it
        applied over the period *ending* at that stamp, after saturation and command
        timeout), shifted to the period they start: exact for a free-running simulation
        whose commands arrive late.
    command_timeout : float, optional
        With ``'command'``: a command older than this (s) counts as 0 V, as plant_sim does.

    Returns
    -------
    t, u_left, u_right, theta_left, theta_right : ndarrays (n,)
        ``joint_states`` stamps (s, duplicates dropped) and, at each, the input held from
        that stamp to the next one and the wheel angles (rad).
    """
    data = reader.read_topics(bag_path, ('wheel_cmd', 'joint_states'), namespace)
    if not data['joint_states']:
        raise ValueError(f'{bag_path}: no joint_states messages')
    js = reader.joint_state_arrays(data['joint_states'])
    keep = _dedupe(js['t'])
    t = js['t'][keep]
    pos = js['position'][keep]
    if not np.all(np.isfinite(pos)):
        bad = int(np.sum(~np.all(np.isfinite(pos), axis=1)))
        raise ValueError(f'{bag_path}: {bad} joint_states without both wheel positions')
    if input == 'applied':
        eff = js['effort'][keep]
        if not np.all(np.isfinite(eff)):
            raise ValueError(f'{bag_path}: joint_states carry no applied efforts; use '
                             "input='command'")
        u = np.vstack([eff[1:], eff[-1:]])             # effort at k+1 acts on [t_k, t_k+1)
    elif input == 'command':
        if not data['wheel_cmd']:
            raise ValueError(f'{bag_path}: no wheel_cmd messages')
        wc = reader.wheel_command_arrays(data['wheel_cmd'])
        ck = _dedupe(wc['t'])
        # of several commands with one stamp the last received wins (as in plant_sim)
        tc = wc['t'][ck]
        last = {}
        for i, ti in enumerate(wc['t']):
            last[ti] = i
        cu = np.array([[wc['left'][last[ti]], wc['right'][last[ti]]] for ti in tc], float)
        pos_c = np.searchsorted(tc, t + 1e-9, side='right') - 1
        u = np.where(pos_c[:, None] >= 0, cu[np.maximum(pos_c, 0)], 0.0)
        if command_timeout is not None and command_timeout > 0:
            age = t - tc[np.maximum(pos_c, 0)]
            u[(pos_c >= 0) & (age > command_timeout + 1e-9)] = 0.0
        u = np.nan_to_num(u, nan=0.0)
    else:
        raise ValueError(f"input must be 'command' or 'applied', got {input!r}")
    return t, u[:, 0].copy(), u[:, 1].copy(), pos[:, 0].copy(), pos[:, 1].copy()


def load_rig_record(bag_path: str | Path, kind: str, *, namespace: str = '',
                    encoder_step: float = 0.0):
    """A whole-robot experiment (:data:`~mip_control.identify.experiments.EXPERIMENTS`
    ``kind``) from a bag of ``wheel_cmd``, ``joint_states`` and ``imu``, as a
    :class:`~mip_control.analysis.rig.RigRecord` (the command held at each joint_states
    stamp, the imu sample of each stamp).

    Raises
    ------
    ValueError
        A topic the experiment needs is missing (one line naming it), or the imu samples do
        not match the joint_states stamps.
    """
    from mip_control.analysis.rig import RigRecord
    from mip_control.identify.experiments import EXPERIMENTS
    data = reader.read_topics(bag_path, ('wheel_cmd', 'joint_states', 'imu'), namespace)
    missing = [k for k in ('wheel_cmd', 'joint_states', 'imu') if not data[k]]
    if missing:
        raise ValueError(f"{bag_path}: no {' and no '.join(missing)} messages (the {kind} "
                         'experiment needs wheel_cmd, joint_states and imu)')
    t, ul, ur, thl, thr = load_experiment(bag_path, namespace=namespace)
    imu = reader.imu_arrays(data['imu'])
    keep = _dedupe(imu['t'])
    ti = imu['t'][keep]
    pos = np.searchsorted(ti, t - 1e-9)
    ok = (pos < ti.size) & (np.abs(ti[np.minimum(pos, ti.size - 1)] - t) < 1e-6)
    if not np.all(ok):
        raise ValueError(f'{bag_path}: {int(np.sum(~ok))} joint_states samples without the imu '
                         'sample of the same stamp')
    idx = keep[pos]
    return RigRecord(t, np.column_stack([ul, ur]), np.column_stack([thl, thr]),
                     imu['gyro'][idx], imu['accel'][idx], EXPERIMENTS[kind].rig, encoder_step)
