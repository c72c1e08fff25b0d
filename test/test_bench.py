"""``mip bench``'s parts: no timing asserted here (that is the benchmark's job), only that
each part measures what it says: every period of the bare loop answered, the plant's
accuracy against a tight reference, the targets marked as the figures say."""
from __future__ import annotations

import copy

import pytest

from mip_control.bench.mpc import mpc_solve_times
from mip_control.bench.plant import drive_figures, plant_figures
from mip_control.cli.bench import TARGETS, format_table
from mip_control.config import load_config


@pytest.mark.parametrize('raw', [False, True], ids=['objects', 'bytes'])
def test_bare_loop_answers_every_period(raw, domain_id, monkeypatch):
    from mip_control.bench.bare_loop import run_bare_loop
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain_id))
    out = run_bare_loop(0.2, raw=raw, wall_timeout=30)
    assert out['periods'] == 40 and out['rtf'] > 0


@pytest.mark.slow
def test_bare_loop_across_processes_counts_every_answered_period(domain_id, monkeypatch):
    """Four processes, 0.5 s of real-time pacing after the chain answered: 100 samples
    measured, each answered one a latency (ms), paced at one sample per 5 ms of wall time."""
    from mip_control.bench.bare_loop import run_bare_realtime
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain_id))
    seconds, n = 0.5, 100
    out = run_bare_realtime(seconds, raw=True, wall_timeout=20)
    assert out['periods'] == n
    assert out['count'] + out['lost'] == n and out['count'] >= 0.9 * n   # best effort: a few
    assert 0 <= out['late'] <= out['count']
    assert 0.02 < out['p50'] <= out['p99'] <= out['max'] < 1000       # ms: not ns, not s
    # paced, not lockstep: the n samples were due n - 1 periods of the 5 ms steady timer
    # apart (more if it skipped some), counted on the timer's schedule. The callbacks'
    # wall times come each its dispatch delay after that, which nothing bounds (a first
    # callback 1.6 ms later than the last made a wall window shorter than n - 1 periods
    # less 1 ms, on a quiet machine)
    assert n - 1 <= out['window_periods'] - 1 < 1.5 * seconds / 0.005
    assert out['window_s'] - 0.005 < 1.5 * seconds
    assert out['startup_s'] > 0


def test_plant_figures_compare_the_same_periods_and_are_accurate():
    f = plant_figures(load_config('mip.yaml'), quick=True)
    assert f['max_error'] < 1e-9                  # one period of ours against DOP853 1e-12
    assert f['period_us'] > f['rk4_step_us'] > 0 and f['substeps'] == 5
    assert f['vs_solve_ivp'] == pytest.approx(f['solve_ivp_period_us'] / f['period_us'])


def test_drive_figures_time_the_real_profile_against_the_ideal_plant():
    f = drive_figures(load_config('mip_real.yaml'), quick=True)
    assert f['nonideal_period_us'] > 0 and f['ideal_period_us'] > 0
    assert f['nonideal_vs_ideal'] == pytest.approx(f['nonideal_period_us']
                                                   / f['ideal_period_us'])
    assert f['nonideal_vs_ideal'] > 1.0            # friction and battery cost something


def test_mpc_solve_times_are_those_of_the_periods_that_solved():
    f = mpc_solve_times(load_config('mip.yaml'))
    assert f['mpc_periods'] == 1800 and 100 < f['mpc_solves'] < f['mpc_periods']
    assert 0 <= f['mpc_fallbacks'] <= 0.01 * f['mpc_solves']
    assert 0 < f['mpc_solve_p50_us'] <= f['mpc_solve_p99_us'] <= f['mpc_solve_max_us']


def _result(**over):
    config = {'substeps': 5, 'rk4_step_us': 7.0, 'period_us': 40.0, 'solve_ivp_period_us': 400.0,
              'control_period_us': 180.0, 'vs_solve_ivp': 10.0, 'vs_control': 4.5,
              'max_error': 1e-13, 'batch_n': 1024, 'batch_msteps': 3.5,
              'estimator_us': 20.0, 'steering_us': 5.0, 'balance_us': 15.0, 'sensors_us': 10.0,
              'plant_us': 45.0, 'loop_rtf': 40.0, 'lockstep_rtf': 10.0, 'ratio_bare': 0.62,
              'ratio_bare_raw': 0.2, 'processes_rtf': 3.4, 'latency_p50_ms': 0.9,
              'latency_p99_ms': 2.5, 'latency_max_ms': 400.0, 'startup_s': 0.9,
              'latency_vs_bare': 1.1, 'latency_vs_bare_raw': 1.3, 'mpc_solve_p50_us': 150.0,
              'mpc_solve_p99_us': 600.0, 'mpc_solve_max_us': 900.0, 'mpc_solves': 600,
              'mpc_fallbacks': 0, 'mpc_periods': 1800, 'ideal_period_us': 40.0,
              'nonideal_period_us': 52.0, 'nonideal_vs_ideal': 1.3}
    bare = {'p50': 0.8, 'p99': 1.7, 'max': 3.5, 'mean': 0.85, 'count': 2000, 'periods': 2000,
            'lost': 0, 'late': 0, 'window_s': 10.0, 'window_periods': 2000, 'startup_s': 0.05}
    result = {'machine': {'cpu': 'test cpu', 'cores': 2, 'python': '3.11', 'rclpy': '7',
                          'load_average': [0.5, 0.5, 0.5]},
              'quick': True, 'rounds': 1, 'bare_rtf': 16.0, 'bare_raw_rtf': 48.0,
              'bare_latency_ms': dict(bare), 'bare_raw_latency_ms': {**bare, 'p50': 0.7},
              'configs': {'mip.yaml': dict(config), 'twsbt.yaml': copy.deepcopy(config)},
              'robots': [{'robots': n, 'rtf_min': 7.0 / n, 'robot_seconds_per_s': 7.0}
                         for n in (1, 2, 4)]}
    for key, value in over.items():
        result['configs']['twsbt.yaml'][key] = value
    return result


def test_table_marks_every_target_met_and_a_missed_one():
    text = format_table(_result())
    assert text.count(' met') == len(TARGETS) and 'MISSED' not in text
    missed = format_table(_result(batch_msteps=2.5))
    line = next(ln for ln in missed.splitlines() if 'robot-steps' in ln)
    assert line.endswith('>= 3 MISSED') and missed.count('MISSED') == 1
    assert '1: 7.00x each' in text and '4: 1.75x each' in text
    bare = text.splitlines()[text.splitlines().index(
        '  bare four-hop loop across processes, real time (columns: objects / bytes)') + 1:]
    assert bare[0].split()[-2:] == ['0.800', '0.700']         # p50: objects, bytes
    assert bare[3].split()[-2:] == ['2000', '2000'] and 'of 2000 periods' in bare[3]
    assert bare[5].split()[-2:] == ['1.30', '1.30']           # ours / bare p50 on bytes
