"""The animation of a run: frame count and timing against the bag, the drawn lean angle."""
from __future__ import annotations

import argparse
import math
import sys

import numpy as np
import pytest
from geometry_msgs.msg import Twist

from mip_control.analysis.animate import AnimationError, RunAnimation, frame_times
from mip_control.bags import writer
from mip_control.cli.analyze import add_analyze_arguments, analyze_main
from mip_control.config import load_config
from mip_control.ros.messages import odometry
from mip_control.view.geometry import RobotGeometry, side_outline

RATE = 200
SPAN = 1.0                      # s from the first to the last sample


@pytest.fixture(scope='module')
def geometry():
    return RobotGeometry.from_model(load_config('mip.yaml').model())


@pytest.fixture(scope='module')
def short_bag(tmp_path_factory):
    """1 s of ground truth (rolling at 0.4 m/s, turning, rocking) and cmd_vel."""
    path = tmp_path_factory.mktemp('anim') / 'run'
    t0 = 3_000_000_000                               # stamps need not start at 0
    with writer.BagWriter(path, 'mcap') as bag:
        bag.add_topic('/ground_truth/odom', 'nav_msgs/msg/Odometry')
        bag.add_topic('/cmd_vel', 'geometry_msgs/msg/Twist')
        for k in range(int(SPAN * RATE) + 1):
            t = k / RATE
            t_ns = t0 + k * 1_000_000_000 // RATE
            msg = odometry(t_ns, 0.4 * t, 0.05 * t, 0.5 * t, 0.1 * math.sin(6 * t), 0.4,
                           0.6 * math.cos(6 * t), 0.5)
            bag.write('/ground_truth/odom', t_ns, writer.serialize(msg))
            if k % 10 == 0:
                c = Twist()
                c.linear.x, c.angular.z = 0.4, 0.5
                bag.write('/cmd_vel', t_ns, writer.serialize(c))
    return path


def _analyze(bag, *argv):
    parser = argparse.ArgumentParser()
    parser.add_argument('--config', default=None)
    parser.add_argument('--set', action='append', default=[])
    add_analyze_arguments(parser)
    return analyze_main(parser.parse_args([str(bag), *argv]))


def test_frame_times_follow_the_run_and_the_speed():
    t = np.linspace(3.0, 5.0, 401)
    np.testing.assert_allclose(frame_times(t, 1.0, 20), 3.0 + np.arange(41) * 0.05)
    np.testing.assert_allclose(frame_times(t, 2.0, 20), 3.0 + np.arange(21) * 0.1)
    assert len(frame_times(t, 0.5, 25)) == 101
    with pytest.raises(AnimationError, match='> 0'):
        frame_times(t, 0.0, 20)


@pytest.mark.slow
def test_gif_has_one_frame_per_20th_of_a_second_of_the_bag(short_bag, tmp_path, capsys):
    from PIL import Image
    out = tmp_path / 'run.gif'
    assert _analyze(short_bag, '--animate', str(out)) == 0
    assert 'animation' in capsys.readouterr().out
    with Image.open(out) as gif:
        assert gif.n_frames == int(SPAN * 20) + 1
        durations = []
        for k in range(gif.n_frames):
            gif.seek(k)
            durations.append(gif.info['duration'])
    assert durations == [50] * gif.n_frames           # real speed: 20 frames a second
    out2 = tmp_path / 'fast.gif'
    assert _analyze(short_bag, '--animate', str(out2), '--speed', '2') == 0
    with Image.open(out2) as gif:
        assert gif.n_frames == int(SPAN * 20 / 2) + 1


@pytest.mark.slow
def test_mp4_with_imageio_ffmpeg(short_bag, tmp_path):
    import imageio_ffmpeg
    out = tmp_path / 'run.mp4'
    assert _analyze(short_bag, '--animate', str(out)) == 0
    frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(out))
    assert frames == int(SPAN * 25) + 1
    assert seconds == pytest.approx(frames / 25, abs=0.05)


def test_mp4_without_imageio_ffmpeg_names_the_extra(short_bag, tmp_path, capsys,
                                                    monkeypatch):
    monkeypatch.setitem(sys.modules, 'imageio_ffmpeg', None)       # not installed
    assert _analyze(short_bag, '--animate', str(tmp_path / 'run.mp4')) == 2
    assert capsys.readouterr().err == ("mip analyze: error: an MP4 needs imageio-ffmpeg: pip "
                                       "install 'mip_balance[view]' (or write a .gif)\n")
    assert not (tmp_path / 'run.mp4').exists()


def test_bad_suffix_is_one_line(short_bag, tmp_path, capsys):
    assert _analyze(short_bag, '--animate', str(tmp_path / 'run.avi')) == 2
    err = capsys.readouterr().err.strip()
    assert err.count('\n') == 0 and '.gif or .mp4' in err


@pytest.mark.parametrize('pitch', [0.3, -0.5])
def test_a_frame_shows_the_body_at_its_pitch(geometry, pitch):
    """The blue pixels of the side view, by their principal axis, lean by the pitch."""
    t = np.array([0.0, 1.0])
    truth = {'t': t, 'v': np.zeros(2), 'phi': np.zeros(2), 'delta': np.zeros(2),
             'X': np.zeros(2), 'Y': np.zeros(2)}
    anim = RunAnimation(geometry, truth, size=(6.0, 3.0), dpi=100)
    try:
        rgb = anim.draw_state(0.5, 1.234, pitch, 0.0, 0.0, 0.0, 0.0)
        np.testing.assert_allclose(anim.body.get_xy()[:4], side_outline(geometry, 0.0, pitch))
        box = anim.side.get_window_extent()
        height = rgb.shape[0]
        rows = slice(int(height - box.y1), int(height - box.y0))
        cols = slice(int(box.x0), int(box.x1))
        side = rgb[rows, cols].astype(int)
        blue = np.all(np.abs(side - (0x2a, 0x6f, 0xd6)) < 10, axis=-1)
        y, x = np.nonzero(blue)
        assert len(x) > 500
        pts = np.stack([x - x.mean(), -(y - y.mean())])       # pixel rows grow downwards
        w, v = np.linalg.eigh(np.cov(pts))
        ax, az = v[:, np.argmax(w)]                           # the body's long axis
        if az < 0:
            ax, az = -ax, -az
        assert math.atan2(ax, az) == pytest.approx(pitch, abs=0.03)
    finally:
        anim.close()
