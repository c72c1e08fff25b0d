"""``mip sweep``: plans, the Dask runner, verdicts and outputs.

The numbers are checked against the one-robot loop (a region-of-attraction boundary
against :class:`~mip_sim.closed_loop.ClosedLoop` on both sides of it) and closed-form
theory (a wheel radius off the design's scales the estimated speed, so the robot drives
at ``r_true / r_design`` of the command). The runner: same seed same numbers, a local
cluster of two worker processes on loopback gives the in-process numbers, Ctrl-C keeps
what finished, a killed worker loses no chunk, the files are written whole, once.
"""
from __future__ import annotations

import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mip_control.cli.main import main
from mip_control.config import load_config
from mip_control.scenario import Scenario
from mip_control.sweep.plan import montecarlo_plan, roa_plan
from mip_control.sweep.report import atomic_write, summarise, verdicts
from mip_control.sweep.runner import open_client, run_plan
from mip_sim.closed_loop import ClosedLoop


@pytest.fixture(scope='module')
def client():
    with open_client(0) as c:
        yield c


def _small_mc(seed=5, runs=8, duration=1.0):
    return montecarlo_plan(load_config('mip.yaml'), runs, 0.2, noise_scale=3.0,
                           latency_max=0.01, duration=duration, seed=seed)


def _same(a, b):
    for k in a.results:
        np.testing.assert_array_equal(a.results[k], b.results[k], err_msg=k)


@pytest.mark.slow
def test_same_seed_same_numbers_other_seed_other_runs(client):
    a, b = _small_mc(), _small_mc()
    for k in a.inputs:
        np.testing.assert_array_equal(a.inputs[k], b.inputs[k])
    assert a.seeds == b.seeds and a.plant == b.plant
    ra, rb = (run_plan(p, client, progress=False, batch=4, chunk_seconds=0.1) for p in (a, b))
    _same(ra, rb)
    assert ra.done.all() and ra.chunks > 3          # several blocks, several slices each
    other = _small_mc(seed=6)
    assert np.abs(other.inputs['pendulum.M_P'] - a.inputs['pendulum.M_P']).min() > 0
    assert 1 <= a.inputs['noise_scale'].min() and a.inputs['noise_scale'].max() <= 3
    assert a.inputs['sensors.latency'].max() <= 0.01
    # efficiencies stay fractions
    assert max(p['motor.eta_m'] for p in a.plant) <= 1.0


@pytest.mark.slow
def test_a_wrong_wheel_radius_scales_the_speed_the_most_sensitive_parameter():
    """The estimator turns encoder angles into travel with the design radius, so a robot
    whose wheels are a factor f larger drives at f times the command: 0.5 m/s commanded,
    tracked from 2.5 s after the change, the speed RMS is 0.5 |f - 1|."""
    cfg = load_config('mip.yaml')
    r = cfg.node_params('plant_sim')['pendulum.r']
    factors = [0.9, 1.0, 1.1]
    loop = ClosedLoop.from_config(cfg, plant=[{'pendulum.r': r * f} for f in factors],
                                  record=False, metrics=True)
    loop.run(3.6, Scenario([{'arm': True}, {'duration': 0.6}, {'duration': 3.0, 'linear': 0.5}]))
    rms = loop.metrics.results()['speed_rms']
    np.testing.assert_allclose(rms, [0.5 * abs(f - 1) for f in factors], atol=0.005)
    assert rms[1] < 0.002


@pytest.mark.slow
def test_montecarlo_summary_names_the_worst_runs_and_the_radius(client):
    plan = montecarlo_plan(load_config('mip.yaml'), 40, 0.2, duration=6.0, seed=1)
    run = run_plan(plan, client, progress=False)
    s = summarise(plan, run)
    assert s['share_balanced'] == 1.0
    assert 0.3 < s['share_ok'] < 1.0                # some runs miss the 10 % on speed
    assert s['sensitivity'][0]['input'] == 'pendulum.r'
    worst = s['worst'][0]
    assert worst['speed_rms_mps'] == pytest.approx(np.nanmax(run.results['speed_rms']))
    assert not verdicts(plan, run)['tracks'][worst['run']]
    assert abs(worst['inputs']['pendulum.r'] - 1) > 0.1


@pytest.mark.slow
def test_roa_boundary_is_the_single_robot_loops(client):
    """The largest recoverable pitch at zero rate that the sweep finds: the one-robot loop
    recovers from it and not from the next grid point out."""
    cfg = load_config('mip.yaml')
    plan = roa_plan(cfg, pitch_max=1.0, rate_max=0.0, grid=11, duration=2.5)
    s = summarise(plan, run_plan(plan, client, progress=False))
    p = s['largest_recoverable_pitch_forward_rad']
    assert 0.3 <= p < 0.85                          # under tip_over_angle
    for pitch, recovered in ((p, True), (p + 0.2, False)):
        loop = ClosedLoop.from_config(cfg, seed=0, overrides={
            'plant_sim': {'initial_state.phi': pitch},
            'balance_controller': plan.overrides['balance_controller']})
        truth = loop.run(2.5, Scenario(plan.steps), cmd_rate=plan.cmd_rate).arrays()[0]
        assert bool(np.abs(truth['phi'][truth['t'] > 2.0]).max() < 0.05) is recovered, pitch


@pytest.mark.slow
def test_ctrl_c_keeps_what_finished(client):
    plan = _small_mc(runs=12)
    full = run_plan(plan, client, progress=False, batch=4, chunk_seconds=0.1)

    def interrupt(chunks, total, runs):
        if runs:                                    # a block has finished
            raise KeyboardInterrupt
    part = run_plan(plan, client, progress=False, batch=4, chunk_seconds=0.1,
                    on_chunk=interrupt)
    # whole blocks kept (more may have finished by the time the rest was cancelled), each
    # run as in the full sweep; the others left empty
    assert part.interrupted and part.done.sum() in (4, 8, 12)
    for k, v in full.results.items():
        np.testing.assert_array_equal(part.results[k][part.done], v[part.done], err_msg=k)
    assert np.isnan(part.results['max_pitch'][~part.done]).all()


@pytest.mark.slow
def test_files_are_written_whole_and_once(tmp_path, capsys):
    out = tmp_path / 'out'
    assert main(['sweep', 'roa', '--config', 'twsbt.yaml', '--grid', '3', '--duration',
                 '0.5', '--out', str(out), '--json', '--no-progress']) == 0
    summary = json.loads(capsys.readouterr().out)
    assert sorted(p.name for p in out.iterdir()) == ['roa.csv', 'roa.png', 'roa_summary.json']
    assert summary['finished'] == 9 and summary['kind'] == 'roa'
    rows = (out / 'roa.csv').read_text().splitlines()
    assert len(rows) == 10 and rows[0].startswith('run,seed,pitch,rate,max_pitch')
    # a write that fails leaves the file it would replace as it was, and no temporary
    target = out / 'roa.csv'
    before = target.read_text()

    def broken(f):
        f.write('half a table')
        raise OSError('disk full')
    with pytest.raises(OSError, match='disk full'):
        atomic_write(target, broken)
    assert target.read_text() == before
    assert sorted(p.name for p in out.iterdir()) == ['roa.csv', 'roa.png', 'roa_summary.json']


def test_bad_arguments_are_one_line_errors(capsys):
    assert main(['sweep', 'montecarlo', '--runs', '0', '--no-progress']) == 2
    assert 'mip: error: --runs must be within' in capsys.readouterr().err


@pytest.mark.parametrize('module, argv', [('distributed', ['--no-progress']), ('tqdm', [])])
def test_without_the_sweep_extra_one_line_names_it(module, argv, monkeypatch, capsys):
    import builtins
    real_import = builtins.__import__

    def no_such_module(name, *args, **kwargs):
        if name.split('.')[0] == module:
            raise ModuleNotFoundError(f"No module named '{module}'", name=module)
        return real_import(name, *args, **kwargs)
    monkeypatch.setattr(builtins, '__import__', no_such_module)
    monkeypatch.delitem(sys.modules, module, raising=False)
    assert main(['sweep', 'roa', '--grid', '3', *argv]) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1 and "pip install 'mip_balance[sweep]'" in lines[0]
    assert f"No module named '{module}'" in lines[0] and not captured.out


def _failing_import(monkeypatch, module, interrupted):
    """Importing ``module`` fails as a C extension's initialisation does: from a Ctrl-C
    (``interrupted``: the ImportError raised from the KeyboardInterrupt) or of its own."""
    import builtins
    real_import = builtins.__import__

    def failing(name, *args, **kwargs):
        if name != module:
            return real_import(name, *args, **kwargs)
        if not interrupted:
            raise ImportError('initialization failed')
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise ImportError('initialization failed') from exc
    monkeypatch.setattr(builtins, '__import__', failing)
    monkeypatch.delitem(sys.modules, module, raising=False)


@pytest.mark.parametrize('module, argv, command', [
    ('distributed', ['sweep', 'roa', '--grid', '3', '--no-progress'], 'sweep'),
    ('mip_control.analysis.model_report', ['model', '--linear-only'], 'model')])
def test_ctrl_c_inside_a_c_extensions_import_is_an_interruption(monkeypatch, capsys, module,
                                                                 argv, command):
    """A SIGINT while a C extension initialises surfaces as ``ImportError: initialization
    failed`` raised from the KeyboardInterrupt: one line and 130, as any Ctrl-C (the sweep
    extra's check, a command's lazy import); the same ImportError of its own in the extra's
    check names the extra."""
    _failing_import(monkeypatch, module, interrupted=True)
    assert main(argv) == 130
    captured = capsys.readouterr()
    assert captured.err == f'mip {command}: interrupted\n' and not captured.out
    if command == 'sweep':
        _failing_import(monkeypatch, module, interrupted=False)
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "the 'sweep' extra" in err and '(initialization failed)' in err


@pytest.mark.slow
def test_two_worker_processes_on_loopback_give_the_in_process_numbers(client):
    import psutil
    plan = _small_mc()
    here = run_plan(plan, client, progress=False, batch=4, chunk_seconds=0.1)
    with open_client(2) as cluster:
        assert len(cluster.nthreads()) == 2
        me = psutil.Process()
        listening = [c.laddr.ip for p in [me, *me.children(recursive=True)]
                     for c in p.net_connections(kind='inet') if c.status == 'LISTEN']
        assert listening and set(listening) == {'127.0.0.1'}
        there = run_plan(plan, cluster, progress=False, batch=4, chunk_seconds=0.1)
    assert there.workers == 2 and there.done.all()
    _same(here, there)


@pytest.mark.faults
def test_a_worker_killed_mid_sweep_loses_no_chunk(client):
    plan = _small_mc(runs=16)
    here = run_plan(plan, client, progress=False, batch=8, chunk_seconds=0.1)
    with open_client(2) as cluster:
        pids = cluster.run(os.getpid)
        killed = []

        def kill(chunks, total, runs):
            if chunks == 2 and not killed:
                victim = sorted(pids.values())[0]
                os.kill(victim, signal.SIGKILL)
                killed.append(victim)
        there = run_plan(plan, cluster, progress=False, batch=8, chunk_seconds=0.1,
                         on_chunk=kill)
        assert killed and killed[0] not in cluster.run(os.getpid).values()
    assert there.done.all() and not there.interrupted
    _same(here, there)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def test_a_scheduler_nobody_runs_is_one_line_at_once(capsys):
    """Nothing listens there: refused at once (distributed itself retried it for its 30 s
    connect timeout, then printed two chained tracebacks)."""
    address = f'tcp://127.0.0.1:{_free_port()}'
    start = time.monotonic()
    assert main(['sweep', 'roa', '--grid', '3', '--duration', '0.5', '--scheduler', address,
                 '--no-progress']) == 2
    assert time.monotonic() - start < 5.0
    assert capsys.readouterr().err == (f'mip sweep roa: error: no Dask scheduler at '
                                       f'{address}: [Errno 111] Connection refused\n')


def test_a_scheduler_that_never_answers_gives_up_after_the_timeout(capsys):
    """A listener that accepts and says nothing kept distributed's Client waiting for
    ever; --scheduler-timeout bounds the whole question."""
    with socket.socket() as silent:
        silent.bind(('127.0.0.1', 0))
        silent.listen(4)
        address = 'tcp://127.0.0.1:%d' % silent.getsockname()[1]
        start = time.monotonic()
        assert main(['sweep', 'roa', '--grid', '3', '--duration', '0.5', '--scheduler',
                     address, '--scheduler-timeout', '0.1', '--no-progress']) == 2
        assert time.monotonic() - start < 5.0
    err = capsys.readouterr().err
    assert err.startswith(f'mip sweep roa: error: no Dask scheduler at {address}: no answer '
                          'within 0.1 s') and err.count('\n') == 1, err


def _table(path):
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.mark.faults
def test_ctrl_c_after_the_first_block_keeps_it_in_the_files(tmp_path, capsys, monkeypatch):
    """A real SIGINT once the first block has finished: exit status 130, one line, and
    the table and the summary hold the finished runs, each as the whole sweep gives it."""
    from mip_control.sweep import runner
    argv = ['sweep', 'roa', '--grid', '6', '--duration', '1.0', '--batch', '6',
            '--chunk-seconds', '0.1', '--no-progress']
    assert main([*argv, '--out', str(tmp_path / 'full')]) == 0
    capsys.readouterr()
    sent, real = [], runner.run_plan

    def interrupted(plan, client, **kw):
        def on_chunk(chunks, total, runs):
            if runs and not sent:                     # the first block is in
                sent.append(runs)
                os.kill(os.getpid(), signal.SIGINT)
        return real(plan, client, on_chunk=on_chunk, **kw)
    monkeypatch.setattr(runner, 'run_plan', interrupted)
    assert main([*argv, '--out', str(tmp_path / 'part')]) == 130
    full, part = _table(tmp_path / 'full' / 'roa.csv'), _table(tmp_path / 'part' / 'roa.csv')
    kept = [row for row in part if row['finished'] == '1']
    summary = json.loads((tmp_path / 'part' / 'roa_summary.json').read_text())
    assert sent == [6] and 6 <= len(kept) < 36 and len(kept) % 6 == 0
    assert summary['interrupted'] is True and summary['finished'] == len(kept)
    assert kept == [full[int(row['run'])] for row in kept]
    assert {row['max_pitch'] for row in part if row['finished'] == '0'} == {'nan'}
    err = capsys.readouterr().err
    assert err == f'mip sweep roa: interrupted; {len(kept)} of 36 runs finished and kept\n'


@pytest.mark.slow
@pytest.mark.faults
@pytest.mark.parametrize('after', [0.2, 1.5, 4.0])
def test_ctrl_c_at_any_moment_is_one_line_and_130(tmp_path, after):
    """A terminal's Ctrl-C (SIGINT to the process group) while mip starts, plans or runs:
    one line, no traceback (a KeyboardInterrupt traceback in 2 of 3 tries at 3 s)."""
    proc = subprocess.Popen([str(Path(sys.executable).parent / 'mip'), 'sweep', 'montecarlo',
                             '--runs', '2000', '--no-progress'], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    time.sleep(after)
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, (out, err)
    assert err.count('\n') == 1 and 'interrupted' in err and 'Traceback' not in err, err

