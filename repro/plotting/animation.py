"""Top-view animation of a run (GIF, and MP4 when ffmpeg is available), written atomically."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Ellipse

from repro.core.scenario import Scenario
from repro.io.atomic import atomic_path
from repro.plotting import style  # noqa: I001  (forces the Agg backend before pyplot)
from repro.plotting.plot import Plot
from repro.plotting.trajectories import draw_obstacles, view_limits
from repro.sim.simulate import SimResult

__all__ = ["animate"]

def _write_movie(fig, draw, frames, path: Path, writer, dpi: float) -> Path:
    """Draw ``frames`` through ``writer`` into a temporary file, then rename it to ``path`` (the MP4).

    One canvas draw per frame (``writer.grab_frame``); FuncAnimation would draw each frame two
    or three times.
    """
    with atomic_path(path) as tmp, plt.rc_context({"savefig.bbox": None}), writer.saving(fig, str(tmp), dpi):
        for k in frames:  # fixed frame size
            draw(int(k))
            writer.grab_frame()
    return path


class _PanningLayers:
    """What does not move in a panning window, drawn once into the background: the y tick labels and both axis
    labels. Everything inside the axes moves (the x grid, the obstacles) or is drawn over what moves (the y grid and
    ticks, drawn after the x axis), so those are drawn on every frame, in matplotlib's order: the frames stay
    bit-identical to full redraws, while the ~12 texts of the still labels (a third of a frame's text) are drawn once.
    """

    _LINES = ("gridOn", "tick1On", "tick2On")
    _LABELS = ("label1On", "label2On")

    def __init__(self, ax):
        self.ax = ax
        tick = ax.yaxis.get_major_ticks()[0]  # the tick the axis copies to every new tick
        self.state = {"gridOn": tick.gridline.get_visible(), "tick1On": tick.tick1line.get_visible(),
                      "tick2On": tick.tick2line.get_visible(), "label1On": tick.label1.get_visible(),
                      "label2On": tick.label2.get_visible()}

    def frames(self, fig) -> None:
        """After the background's draw (both axes animated: not drawn), the y axis' labels and the x axis label
        drawn into it; then the y axis draws its lines only, and no axis its label."""
        self.ax.yaxis.set_tick_params(**{k: False for k in self._LINES})
        self.ax.draw_artist(self.ax.yaxis)
        fig.draw_artist(self.ax.xaxis.label)
        self.ax.yaxis.set_tick_params(**{k: self.state[k] for k in self._LINES}, **{k: False for k in self._LABELS})
        self.ax.xaxis.label.set_visible(False)
        self.ax.yaxis.label.set_visible(False)

    def restore(self) -> None:
        self.ax.yaxis.set_tick_params(**self.state)
        self.ax.xaxis.label.set_visible(True)
        self.ax.yaxis.label.set_visible(True)


def _write_gif(fig, draw, frames, path: Path, fps: int, dpi: float, animated: list | None,
               layers: _PanningLayers | None = None) -> Path:
    """The GIF of ``frames``, written atomically: every frame drawn once on the Agg canvas and given its own
    256-colour palette by Pillow's fast octree (~3 ms a frame; colours within a few levels of the drawing).

    Matplotlib's PillowWriter has Pillow build each palette by median cut (~50 ms a frame, a third of the
    animation's time, measured), for no visible difference on these flat-coloured drawings.
    With ``animated`` (the artists that change from frame to frame) the rest is drawn once and every frame
    only restores it and draws those artists on top, in z-order (blitting); ``layers`` splits the axes of a
    panning window into its still and moving parts (:class:`_PanningLayers`).
    """
    from PIL import Image

    fig.set_dpi(dpi)
    canvas = fig.canvas
    background = None
    if animated:
        for a in animated:
            a.set_animated(True)
        canvas.draw()
        if layers is not None:
            layers.frames(fig)
        background = canvas.copy_from_bbox(fig.bbox)
        animated = sorted(animated, key=lambda a: a.get_zorder())  # stable: ties keep the axes' drawing order
    images = []
    try:
        for k in frames:
            draw(int(k))
            if background is None:
                canvas.draw()
            else:
                canvas.restore_region(background)
                for a in animated:
                    a.axes.draw_artist(a) if a.axes is not None else fig.draw_artist(a)
            # RGBA straight from the canvas buffer: a strided [..., :3] view cost a copy in fromarray (~2 ms a frame)
            rgb = Image.frombuffer("RGBA", canvas.get_width_height(), canvas.buffer_rgba(), "raw", "RGBA", 0, 1)
            images.append(rgb.convert("RGB").quantize(colors=256, method=Image.Quantize.FASTOCTREE))
    finally:
        for a in animated or []:
            a.set_animated(False)
        if layers is not None:
            layers.restore()
    with atomic_path(path) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=round(1000 / fps),
                       loop=0)
    return path


def animate(s: Scenario, res: SimResult, out_path: str | Path, *, fps: int = 12, max_frames: int = 150,
            window_m: float = 26.0, dpi: float = 100, body_scale: float = 0.5, blit: bool = True) -> list[Path]:
    """Top-view animation of a run: GIF (:func:`_write_gif`), plus MP4 when ffmpeg is available.

    At most ``max_frames`` evenly spaced steps are drawn at ``fps`` frames per second. A run wider
    than ``window_m`` [m] is followed by a camera window of that width centred ahead of the UAVs. With ``blit``
    the still parts are drawn once and each frame draws only what changes (the frames are bit-identical
    either way, tested): with a still window the UAVs, shapes and title; with a panning one also the grid, ticks,
    obstacles and spines, the tick labels of y and both axis labels staying in the background
    (:class:`_PanningLayers`; measured: letters 5.0 -> 3.6 s CPU, hexagon 4.3 -> 3.4 s). Obstacles outside
    the window are not drawn (they would draw no pixel).

    Returns
    -------
    list of Path
        The files written (``out_path`` with suffix ``.gif``, and ``.mp4`` if written).
    """
    from matplotlib import animation

    out = Path(out_path).with_suffix(".gif")
    out.parent.mkdir(parents=True, exist_ok=True)
    K = res.t.size - 1
    frames = np.unique(np.linspace(0, K, min(max_frames, K + 1)).round().astype(int))
    lo, hi = view_limits(s, res)
    width = min(window_m, float(hi[0] - lo[0]))
    height = float(hi[1] - lo[1])
    style.apply_style()
    ax_w = 5.4  # axes size [in] fixed by the equal aspect; fixed margins keep labels and title inside
    ax_h = ax_w * height / width
    left, right, bottom, top = 0.5, 0.1, 0.42, 0.25
    fig, ax = plt.subplots(figsize=(ax_w + left + right, ax_h + bottom + top))
    fig.subplots_adjust(left=left / fig.get_figwidth(), right=1 - right / fig.get_figwidth(),
                        bottom=bottom / fig.get_figheight(), top=1 - top / fig.get_figheight())
    p = res.x[..., :2]
    plot = Plot(fig, [ax])
    draw_obstacles(ax, s, plot)
    obstacles = list(ax.patches)  # bodies and rings in the order drawn (they overlap where cylinders are close)
    margin = 1.0  # [m] beyond the drawn radius: the line width and antialiasing stay far inside it
    obstacle_reach = [(c.center[0], c.radius + margin) for c in obstacles]

    def window_x0(k: int) -> float:
        """Left edge [m] of the camera window at step ``k``: centred ahead of the UAVs, inside the run's limits."""
        return min(max(float(p[k, :, 0].mean()) - 0.4 * width, lo[0]), hi[0] - width)

    a, b = np.asarray(s.nmpc.theta[:2], float) * body_scale
    trails = [ax.plot([], [], color=style.uav_color(i), lw=0.8, zorder=3)[0] for i in range(s.n_agents)]
    bodies = []
    for i in range(s.n_agents):
        e = Ellipse(tuple(p[0, i]), 2 * a, 2 * b, fc=style.uav_color(i), ec="k", lw=0.5, zorder=5)
        ax.add_patch(e)
        bodies.append(e)
    n_lines = max(len(ph.polylines) for ph in s.phases)
    shapes = [ax.plot([], [], color=style.SHAPE_COLOR, lw=3.0, zorder=4, solid_capstyle="round")[0]
              for _ in range(n_lines)]
    ax.set_aspect("equal")
    ax.set_ylim(lo[1], hi[1])
    ax.set_xlabel("$x$ [m]")
    ax.set_ylabel("$y$ [m]")
    title = ax.set_title("")

    def draw(k):
        for i in range(s.n_agents):
            trails[i].set_data(p[: k + 1, i, 0], p[: k + 1, i, 1])
            bodies[i].set_center(tuple(p[k, i]))
        ph = s.phases[int(res.phase[k])]
        for j, line in enumerate(shapes):
            if j < len(ph.polylines):
                pts = p[k, np.asarray(ph.polylines[j]) - 1]
                line.set_data(pts[:, 0], pts[:, 1])
            else:
                line.set_data([], [])
        x0 = window_x0(k)
        ax.set_xlim(x0, x0 + width)
        for patch, (xc, reach) in zip(obstacles, obstacle_reach, strict=True):
            patch.set_visible(x0 - reach < xc < x0 + width + reach)  # outside the window it draws no pixel
        title.set_text(f"{s.name}   t = {res.t[k]:5.1f} s   phase {ph.name}")

    # The labels and the title sit where matplotlib puts them on the first frame, and stay there: the tick
    # labels keep their sizes as the window pans, so placing them again on every frame (two thirds of a frame's
    # text layout, measured) changes nothing.
    draw(int(frames[0]))
    fig.set_dpi(dpi)
    fig.canvas.draw()
    to_axes = ax.transAxes.inverted()
    x, y = ax.xaxis.label.get_position()  # (axes x, display y)
    ax.xaxis.set_label_coords(x, to_axes.transform((0.0, y))[1])
    x, y = ax.yaxis.label.get_position()  # (display x, axes y)
    ax.yaxis.set_label_coords(to_axes.transform((x, 0.0))[0], y)
    ax.set_title(title.get_text(), y=title.get_position()[1])
    movers = trails + bodies + shapes + [title]
    x0s = {window_x0(k) for k in frames.tolist()}
    layers = None
    if blit and len(x0s) > 1:  # a panning window: the axes' grid, ticks, obstacles and spines move too
        movers += [ax.xaxis, *obstacles, *ax.spines.values(), ax.yaxis]  # ties keep this order: x axis first
        layers = _PanningLayers(ax)
    try:
        written = [_write_gif(fig, draw, frames, out, fps, dpi, movers if blit else None, layers)]
        if animation.FFMpegWriter.isAvailable():
            mp4 = animation.FFMpegWriter(fps=fps)
            written.append(_write_movie(fig, draw, frames, out.with_suffix(".mp4"), mp4, dpi))
    finally:
        plt.close(fig)
    return written
