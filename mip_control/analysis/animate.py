"""An animation of a run: the robot from the side and from above (matplotlib; no rclpy).

Left, the side view, centred on the axle: ground (its marks scroll as the robot rolls),
wheel with a spoke that turns, the body box leaning by the pitch
(:func:`~mip_control.view.geometry.side_outline`, equal scales) and the lean angle.
Right, the top view: the whole path faint, the path so far, the robot as an arrow along
its heading. Above both: the time, the commanded speed and yaw rate (``cmd_vel``) and the
true speed.

Frames are spaced ``speed / fps`` seconds of the run apart (real speed by default), so a
run of ``T`` s gives ``floor(T fps / speed) + 1`` frames played in ``T / speed`` s. GIF
(Pillow) at 20 fps, whose 50 ms a GIF stores exactly; MP4 (``imageio-ffmpeg``'s ffmpeg)
at 25 fps. Only the moving artists are redrawn for each frame (blitting over the axes
drawn once), which makes a frame a few milliseconds.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from mip_control.analysis.plotting import _pyplot
from mip_control.view.geometry import RobotGeometry, side_outline

__all__ = ['FPS', 'AnimationError', 'frame_times', 'RunAnimation', 'animate_run']

#: Frames per second by file suffix.
FPS = {'.gif': 20, '.mp4': 25}
_BODY, _WHEEL, _PATH, _SPOKE = '#2a6fd6', '#222222', '#888888', '#f2d43a'


class AnimationError(ValueError):
    """The animation cannot be written (format, missing data or encoder)."""


def frame_times(t: np.ndarray, speed: float = 1.0, fps: float = 20.0) -> np.ndarray:
    """Run times of the frames: from the first to the last sample, ``speed / fps`` apart."""
    if speed <= 0 or fps <= 0:
        raise AnimationError(f'speed and fps must be > 0, got {speed:g} and {fps:g}')
    span = float(t[-1] - t[0])
    n = int(math.floor(span * fps / speed + 1e-9)) + 1
    return t[0] + np.arange(n) * (speed / fps)


class _Gif:
    def __init__(self, path: Path, fps: int):
        self.path, self.fps, self.frames = path, fps, []

    def add(self, rgb: np.ndarray) -> None:
        from PIL import Image
        self.frames.append(Image.fromarray(rgb).quantize(
            colors=64, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE))

    def close(self) -> None:
        first, *rest = self.frames
        first.save(self.path, save_all=True, append_images=rest,
                   duration=int(round(1000 / self.fps)), loop=0)


class _Mp4:
    def __init__(self, path: Path, fps: int):
        try:
            import imageio_ffmpeg
        except ImportError:
            raise AnimationError("an MP4 needs imageio-ffmpeg: pip install "
                                 "'mip_balance[view]' (or write a .gif)") from None
        self.path, self.fps, self.writer, self._new = path, fps, None, imageio_ffmpeg

    def add(self, rgb: np.ndarray) -> None:
        if self.writer is None:
            self.writer = self._new.write_frames(str(self.path), (rgb.shape[1], rgb.shape[0]),
                                                 fps=self.fps, codec='libx264',
                                                 macro_block_size=2)
            self.writer.send(None)
        self.writer.send(np.ascontiguousarray(rgb))

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def _sink(path: Path):
    if path.suffix not in FPS:
        raise AnimationError(f'{path}: the animation is written as .gif or .mp4')
    kind = _Gif if path.suffix == '.gif' else _Mp4
    return kind(path, FPS[path.suffix])


class RunAnimation:
    """The figure of the animation, drawn at any time of the run (module docstring).

    Parameters
    ----------
    geometry : RobotGeometry
    truth : dict of arrays
        ``t``, ``v``, ``phi``, ``delta``, ``X``, ``Y`` (:func:`~mip_control.bags.writer.
        odometry_arrays`, or ``odom`` when the bag has no ground truth).
    command : dict of arrays, optional
        ``t``, ``v``, ``w`` of ``cmd_vel``.
    """

    def __init__(self, geometry: RobotGeometry, truth: dict, command: dict | None = None, *,
                 title: str | None = None, size=(9.0, 4.0), dpi: int = 80):
        if truth is None or len(truth['t']) < 2:
            raise AnimationError('the run has no odometry to animate (ground_truth/odom '
                                 'or odom)')
        self.g = geometry
        self.t = np.asarray(truth['t'], float)
        v = np.asarray(truth['v'], float)
        self.series = {k: np.asarray(truth[k], float) for k in ('phi', 'X', 'Y', 'v')}
        self.series['distance'] = np.concatenate(
            [[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(self.t))])
        self.series['delta'] = np.unwrap(np.asarray(truth['delta'], float))
        self.command = command if command is not None and len(command['t']) else None
        plt = _pyplot()
        self.fig, (self.side, self.top) = plt.subplots(
            1, 2, figsize=size, dpi=dpi, gridspec_kw={'width_ratios': [1.2, 1.0]})
        self._setup_side(title)
        self._setup_top()
        self.text = self.fig.text(0.5, 0.97, '', ha='center', va='top', family='monospace',
                                  fontsize=9, animated=True)
        self.fig.canvas.draw()
        self._background = self.fig.canvas.copy_from_bbox(self.fig.bbox)

    def _moving(self, artist):
        artist.set_animated(True)
        return artist

    def _setup_side(self, title) -> None:
        from matplotlib.collections import LineCollection
        from matplotlib.patches import Circle, Polygon
        g, ax = self.g, self.side
        h = g.body_height
        self.half_width = max(1.2 * h, 6 * g.wheel_radius)
        ax.axhline(0.0, color='k', lw=1.5)
        self.marks = ax.add_collection(self._moving(LineCollection([], colors='k', lw=1.0)))
        self.body = ax.add_patch(self._moving(Polygon(side_outline(g, 0.0, 0.0), closed=True,
                                                      color=_BODY, zorder=2)))
        self.wheel = ax.add_patch(self._moving(Circle((0.0, g.wheel_radius), g.wheel_radius,
                                                      color=_WHEEL, zorder=3)))
        self.spoke = self._moving(ax.plot([], [], color=_SPOKE, lw=2, zorder=4)[0])
        ax.plot([0.0, 0.0], [g.wheel_radius, g.wheel_radius + 1.15 * h], color='k', ls=':',
                lw=0.8, zorder=1)
        self.lean = self._moving(ax.text(0.02, 0.95, '', transform=ax.transAxes, va='top',
                                         fontsize=8))
        ax.set_xlim(-self.half_width, self.half_width)
        ax.set_ylim(-0.1 * h, 1.3 * h + g.wheel_radius)
        ax.set_aspect('equal', adjustable='box')
        ax.set_xlabel('from the axle (m); the ground marks are fixed')
        ax.set_ylabel('height (m)')
        ax.set_title(title or 'side', fontsize=8)

    def _setup_top(self) -> None:
        from matplotlib.patches import Polygon
        ax, X, Y = self.top, self.series['X'], self.series['Y']
        ax.plot(X, Y, color=_PATH, lw=0.8, alpha=0.4)
        self.path = self._moving(ax.plot([], [], color=_BODY, lw=1.5)[0])
        span = max(np.ptp(X), np.ptp(Y), 4 * self.g.track)
        self.arrow_size = max(1.5 * self.g.body_depth, 0.05 * span)
        cx, cy = 0.5 * (X.max() + X.min()), 0.5 * (Y.max() + Y.min())
        half = 0.5 * span + 1.5 * self.arrow_size
        ax.set_xlim(cx - half, cx + half)
        ax.set_ylim(cy - half, cy + half)
        ax.set_aspect('equal', adjustable='box')
        self.marker = ax.add_patch(self._moving(Polygon(np.zeros((3, 2)), closed=True,
                                                        color=_BODY, zorder=3)))
        ax.set_xlabel('x (m, odom)')
        ax.set_ylabel('y (m)')
        ax.set_title('top', fontsize=9, loc='right')
        ax.grid(True, alpha=0.3)

    def _command(self, t: float) -> tuple[float, float]:
        c = self.command
        if c is None:
            return math.nan, math.nan
        k = int(np.searchsorted(c['t'], t, side='right')) - 1
        return (0.0, 0.0) if k < 0 else (float(c['v'][k]), float(c['w'][k]))

    def draw(self, t: float) -> np.ndarray:
        """The frame at time ``t`` of the run (s, message stamps), as RGB pixels."""
        at = {k: float(np.interp(t, self.t, s)) for k, s in self.series.items()}
        return self.draw_state(t, at['distance'], at['phi'], at['X'], at['Y'], at['delta'],
                               at['v'], *self._command(t))

    def draw_state(self, t: float, distance: float, pitch: float, X: float, Y: float,
                   yaw: float, speed: float, cmd_speed: float = math.nan,
                   cmd_yaw_rate: float = math.nan) -> np.ndarray:
        """The frame of one state (what :meth:`draw` interpolates), as RGB pixels."""
        g = self.g
        r, step = g.wheel_radius, g.grid_spacing
        self.body.set_xy(side_outline(g, 0.0, pitch))
        # forward to the right: the wheel turns clockwise by distance / r
        a = distance / r
        self.spoke.set_data([0.0, r * math.sin(a)], [r, r + r * math.cos(a)])
        k = np.arange(math.floor((distance - self.half_width) / step),
                      math.ceil((distance + self.half_width) / step) + 1)
        x = k * step - distance
        self.marks.set_segments([[(v, -0.06 * g.body_height), (v, 0.0)] for v in x])
        self.lean.set_text(f'pitch {pitch:+.3f} rad ({math.degrees(pitch):+.1f} deg)\n'
                           f'rolled {distance:+.2f} m')
        upto = self.t <= t
        self.path.set_data(self.series['X'][upto], self.series['Y'][upto])
        s = self.arrow_size
        local = np.array([[s, 0.0], [-0.5 * s, 0.4 * s], [-0.5 * s, -0.4 * s]])
        c, sn = math.cos(yaw), math.sin(yaw)
        self.marker.set_xy(np.array([X, Y]) + local @ np.array([[c, sn], [-sn, c]]))
        self.text.set_text(f't = {t:6.2f} s   cmd_vel {cmd_speed:+.2f} m/s {cmd_yaw_rate:+.2f} '
                           f'rad/s   speed {speed:+.2f} m/s')
        canvas = self.fig.canvas
        canvas.restore_region(self._background)
        for artist in (self.marks, self.body, self.wheel, self.spoke, self.lean):
            self.side.draw_artist(artist)
        self.top.draw_artist(self.path)
        self.top.draw_artist(self.marker)
        self.fig.draw_artist(self.text)
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    def save(self, path: str | Path, speed: float = 1.0, sink=None) -> dict:
        """Write the animation (through ``sink``, made for ``path`` if not given); returns
        ``{'path', 'frames', 'fps', 'duration'}``."""
        sink = _sink(Path(path)) if sink is None else sink
        times = frame_times(self.t, speed, sink.fps)
        try:
            for t in times:
                sink.add(self.draw(float(t)))
        finally:
            sink.close()
        return {'path': str(path), 'frames': len(times), 'fps': sink.fps,
                'duration': len(times) / sink.fps}

    def close(self) -> None:
        """Release the figure."""
        _pyplot().close(self.fig)


def animate_run(path: str | Path, geometry: RobotGeometry, truth: dict,
                command: dict | None = None, *, speed: float = 1.0,
                title: str | None = None) -> dict:
    """Write the animation of a run to ``path`` (.gif or .mp4); see :meth:`RunAnimation.save`."""
    sink = _sink(Path(path))       # a bad suffix, no MP4 writer: refused before drawing
    anim = RunAnimation(geometry, truth, command, title=title)
    try:
        return anim.save(path, speed, sink)
    finally:
        anim.close()
