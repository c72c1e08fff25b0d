"""Closed-loop metrics of a recorded run, read from its bag (no rclpy; ``mip analyze BAG``).

Reads any rosbag2 bag (``mip record``, ``mip run``, ``ros2 bag record``) with rosbags and
reports the :func:`mip_control.analysis.metrics.summary` table (computed on
``ground_truth/odom`` when the bag has it, else on ``odom``; the tracking against the
effective command, the one the controllers obeyed), the speed-step overshoot, the
estimator error (``odom`` vs ``ground_truth/odom`` at equal stamps), the share of saturated
wheel commands and the latencies.

Loop latency has one meaning, the one ``mip run`` prints: plant_sim's wall time from a
sample going out to the first ``wheel_cmd`` stamped with it coming back, over the last
60 s (its diagnostics ``loop_latency_*_ms``; here the last plant_sim status of the robot's
namespace in the bag's ``diagnostics``:
:func:`~mip_control.conventions.interface.plant_loop_latency`). It alone is compared with
the delay margin of the loops as designed from ``--config``/``--set``
(:mod:`mip_control.analysis.margins`, as ``mip model`` reports it), the latency the loop
tolerates. Two command delays beside it, each under its own name and never compared with
the margin:

- the recorder's arrival lag on the bag clock: each ``wheel_cmd`` carries the stamp of the
  samples it answers (``docs/interface.md``); its bag timestamp (arrival at the recorder,
  on the recorder's clock: ``/clock`` for ``mip run``'s bags) minus that stamp. It adds how
  late ``/clock`` and the command reach the recorder;
- sensor to command at the recorder, wall: ``mip record``'s arrival of the first
  ``imu``/``joint_states`` of a stamp to arrival of its ``wheel_cmd`` (``custom_data``
  ``mip_record.sensor_to_command_wall``; older bags: ``mip_record.loop_latency_wall``). It
  leaves out the plant's legs (the sample's way out, the command's way back).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from mip_control.analysis.metrics import (
    CommandRules,
    format_summary,
    percentiles,
    step_overshoot,
    summary,
)
from mip_control.bags import reader
from mip_control.conventions.interface import plant_loop_latency

__all__ = ['ANALYZE_TOPICS', 'load_run', 'analyze_run', 'jsonable', 'design_delay_margins',
           'format_analysis']

ANALYZE_TOPICS = ('ground_truth/odom', 'odom', 'cmd_vel', 'wheel_cmd')
_STATUS_TOPIC = 'diagnostics'        # plant_sim's loop latency (read, not counted)
_METRIC_TOPICS = ('ground_truth/odom', 'odom', 'wheel_cmd')    # at least one of these
_SAME_CLOCK_S = 60.0     # |receive - stamp| below this: bag time and stamps share a clock


def _clock_kind(meta: dict, stamped: dict | None) -> str:
    custom = meta.get('custom_data') or {}
    if 'mip_record.clock' in custom:
        return custom['mip_record.clock']
    if stamped is not None and len(stamped['t']):
        same = np.median(np.abs(stamped['t_rx'] - stamped['t'])) < _SAME_CLOCK_S
        return 'same as stamps' if same else 'different from stamps'
    return 'unknown'


def _plant_status(msgs, namespace: str) -> dict[str, str] | None:
    """The values of the last plant_sim status (of this namespace) in ``diagnostics``."""
    ns = namespace.strip('/')
    plant = ('/' + ns if ns else '') + '/plant_sim'
    found = None
    for _, msg in msgs:
        for status in msg.status:
            if status.name == 'mip_balance/plant_sim' and status.hardware_id == plant:
                found = {kv.key: kv.value for kv in status.values}
    return found


def _has_storage_file(bag_path) -> bool:
    from mip_control.bags.salvage import storage_file
    try:
        storage_file(bag_path)
        return True
    except reader.BagError:
        return False


def _why_salvage(bag_path) -> str:
    if not (Path(bag_path) / 'metadata.yaml').exists():
        return 'no metadata.yaml'
    return 'its MCAP file has no footer'


def load_run(bag_path: str | Path, namespace: str = '') -> dict:
    """The bag's series as dicts of arrays: ``truth``, ``estimate``, ``command``, ``wheel``
    (``None`` when the topic is absent), plus ``counts``, ``metadata``, ``clock``,
    ``plant_status`` (the values of plant_sim's last diagnostics, or ``None``) and
    ``salvaged`` (``None``, or why and what was read of a bag that was not closed, or that
    the normal reader cannot read: :mod:`mip_control.bags.salvage`).

    Unstamped ``cmd_vel`` times are the bag times; when the bag clock differs from the
    message stamps (e.g. a wall-clock bag of a sim-time run), they are mapped onto the
    stamps through the receive times of ``odom``/``ground_truth/odom``.

    Raises
    ------
    BagError
        Unreadable, or none of ``ground_truth/odom``, ``odom``, ``wheel_cmd`` in it.
    """
    from mip_control.bags import salvage as bag_salvage
    salvaged = None
    topics = ANALYZE_TOPICS + (_STATUS_TOPIC,)
    why = _why_salvage(bag_path) if bag_salvage.needs_salvage(bag_path) else None
    if why is None:
        try:
            data = reader.read_topics(bag_path, topics, namespace)
            meta = reader.read_metadata(bag_path)
            present = [t['topic_metadata']['name']
                       for t in meta.get('topics_with_message_count', []) if t['message_count']]
        except (reader.BagError, KeyError, TypeError, AttributeError) as exc:
            if not _has_storage_file(bag_path):
                raise reader.BagError(str(exc)) from None       # nothing to salvage from
            why = f'the normal reader failed ({str(exc).removeprefix(f"{bag_path}: ")})'
    if why is not None:
        data, report = bag_salvage.read_salvaged(bag_path, topics, namespace)
        meta, salvaged, present = {}, f'{why}: {report.line()}', list(report.topics)
    plant_status = _plant_status(data.pop(_STATUS_TOPIC, None) or (), namespace)
    if not any(data.get(t) for t in _METRIC_TOPICS):
        ns = f" under namespace '{namespace}'" if namespace else ''
        raise reader.BagError(f'{bag_path}: no ground_truth/odom, odom or wheel_cmd messages{ns} '
                         f"(what the metrics need); the bag has: {', '.join(present) or 'none'}")

    def conv(topic, fn):
        return fn(data[topic]) if data.get(topic) else None

    truth = conv('ground_truth/odom', reader.odometry_arrays)
    estimate = conv('odom', reader.odometry_arrays)
    command = conv('cmd_vel', reader.twist_arrays)
    wheel = conv('wheel_cmd', reader.wheel_command_arrays)
    ref = truth if truth is not None else estimate
    clock = _clock_kind(meta, ref if ref is not None else wheel)
    if (command is not None and ref is not None and len(ref['t']) > 1
            and np.median(np.abs(ref['t_rx'] - ref['t'])) >= _SAME_CLOCK_S):
        command['t'] = np.interp(command['t_rx'], ref['t_rx'], ref['t'])
    return {'truth': truth, 'estimate': estimate, 'command': command, 'wheel': wheel,
            'counts': {t: len(v) for t, v in data.items()}, 'metadata': meta, 'clock': clock,
            'plant_status': plant_status, 'salvaged': salvaged}


def analyze_run(run: dict, limit: float, settle_band: float = 0.01,
                rules: CommandRules | None = None) -> dict:
    """Metrics of :func:`load_run`'s result (JSON-ready, NaN as ``None``); ``rules``: how
    the controllers of the run obeyed ``cmd_vel`` (``CommandRules.of`` its config)."""
    truth, estimate = run['truth'], run['estimate']
    primary = truth if truth is not None else estimate
    out = {'topics': run['counts'], 'clock': run['clock'], 'limit': limit,
           'metrics_from': 'ground_truth/odom' if truth is not None else
           ('odom' if estimate is not None else 'wheel_cmd'), 'salvaged': run.get('salvaged')}
    m = {}
    if primary is not None and len(primary['t']):
        m = summary(primary, estimate if truth is not None else None, run['command'],
                    run['wheel'], limit, settle_band=settle_band, rules=rules)
        if run['command'] is not None:
            m['speed_overshoot'] = step_overshoot(primary['t'], primary['v'],
                                                  run['command']['t'], run['command']['v'])
    elif run['wheel'] is not None:
        m = summary({'t': np.zeros(0)}, None, None, run['wheel'], limit)
    out['metrics'] = m
    out['loop_latency_ms'] = plant_loop_latency(run.get('plant_status'))
    delay = {'bag_clock': None, 'sensor_to_command_wall': None}
    wheel = run['wheel']
    if wheel is not None and len(wheel['t']):
        d = wheel['t_rx'] - wheel['t']
        if np.median(np.abs(d)) < _SAME_CLOCK_S:
            delay['bag_clock'] = percentiles(d * 1e3)
    custom = run['metadata'].get('custom_data') or {}
    for key in ('mip_record.sensor_to_command_wall', 'mip_record.loop_latency_wall'):
        if key in custom:                 # (the second: bags of before the rename)
            delay['sensor_to_command_wall'] = json.loads(custom[key])
            break
    out['command_delay_ms'] = delay
    return jsonable(out)


def jsonable(x):
    """``x`` with NaN and infinite floats as ``None`` and numpy scalars as Python ones."""
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return None if not math.isfinite(x) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    return x


def _fmt_lat(d: dict | None) -> str:
    if not d or not d.get('count'):
        return 'n/a'
    return (f"p50 {d['p50']:.3f}  p90 {d['p90']:.3f}  p99 {d['p99']:.3f}  max {d['max']:.3f} "
            f"ms ({d['count']} commands)")


def design_delay_margins(config=None, sets=()) -> dict | None:
    """Delay margins (ms) of the designed balance and steering loops, and their minimum;
    ``None`` when a loop cannot be designed or has none. ``config``: a
    :class:`~mip_control.config.Config`, or what :func:`load_config` takes."""
    from mip_control.analysis.margins import design_margins
    from mip_control.config import Config, load_config
    from mip_control.control.balance import balance_config
    from mip_control.control.design import DesignError
    from mip_control.control.steering import steering_config
    cfg = config if isinstance(config, Config) else load_config(config, sets)
    model = cfg.model('balance_controller')
    try:
        m = design_margins(
            balance_config(model, cfg.node_params('balance_controller')).design,
            steering_config(model, cfg.node_params('steering_controller')).design)
    except DesignError:
        return None                              # mip model names why; no margin to show
    out = {name: m[name]['delay_margin_ms'] for name in ('balance', 'steering')}
    known = [v for v in out.values() if v is not None]      # None: no gain crossover
    out['loop'] = min(known) if known else None
    return out


def _fmt_margin(dm: dict, result: dict) -> str:
    loop = result.get('loop_latency_ms')
    if loop is None:
        seen = "; the bag holds no loop latency to compare (plant_sim's diagnostics)"
    else:
        seen = f"; the loop's p99 latency is {loop['p99']:.3f} ms (plant_sim)"

    def ms(v):
        return 'none (no crossover)' if v is None else f'{v:.2f} ms'
    return (f"balance {ms(dm['balance'])}, steering {ms(dm['steering'])}: the loop "
            f"tolerates {ms(dm['loop'])} of latency{seen}")


def format_analysis(result: dict) -> str:
    """Text report of :func:`analyze_run`."""
    m = {k: (math.nan if v is None else v) for k, v in result['metrics'].items()}
    lines = [f"  topics: {', '.join(f'{t} {n}' for t, n in result['topics'].items())}",
             f"  metrics from {result['metrics_from']}; bag clock: {result['clock']}; "
             f"actuator limit {result['limit']:g}"]
    lines.append(format_summary(m))
    if 'speed_overshoot' in m:
        value = m['speed_overshoot']
        lines.append(f"  {'speed step overshoot':<26} " + (
            f'{value:>10.4f} fraction' if math.isfinite(value) else 'no speed step in this run'))
    lat, delay = result.get('loop_latency_ms'), result['command_delay_ms']
    lines.append('  loop latency p50/p99/max:                          ' + (
        'n/a (no plant_sim diagnostics in the bag)' if not lat else
        f"{lat['p50']:.3f} / {lat['p99']:.3f} / {lat['max']:.3f} ms (plant_sim: a sample out "
        'to its wheel_cmd back, wall time, the last 60 s)'))
    lines.append('  recorder arrival lag, wheel_cmd bag time - stamp (bag clock): '
                 + _fmt_lat(delay['bag_clock']))
    lines.append('  sensor -> wheel_cmd at the recorder, wall:         '
                 + _fmt_lat(delay['sensor_to_command_wall']))
    if result.get('delay_margin_ms'):
        lines.append('  delay margin of the design (mip model):            '
                     + _fmt_margin(result['delay_margin_ms'], result))
    return '\n'.join(lines)
