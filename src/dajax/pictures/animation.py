"""Animations of rollouts: both arms, the object and its reference, the contact force.

``animate`` draws one rollout, or several overlaid (of one system, at the same sample
times: a preset against tuned gains, say), in two panels: the whole workspace, and a
close-up that follows the object's reference pose, where millimetres of tracking error
show. Every frame has both arms' links and joints, the object the leader holds, the object
at its reference pose as a grey ghost, the force the follower applies to the object as an
arrow scaled in newtons (each panel has a scale bar) and the time. ``save_animation``
writes a GIF or an MP4, atomically. The geometry is [`dajax.joint_positions`][dajax.joint_positions]
and ``dajax.model.dynamics.contact_pose`` of the trajectory's joint angles.

Frames are taken every ``1 / fps`` seconds of simulated time (25 per second by default) and
play in real time: a 3 s rollout gives 76 frames.

matplotlib is imported when the first animation is made.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import jax
import numpy as np

from ..core._validate import check_number, check_type
from ..core.storage import atomic_path
from ..model.dynamics import contact_pose, object_pose
from ..model.kinematics import joint_positions
from ..model.system import DualArm
from ..simulation.rollouts import Trajectory
from ._movie import gif_writer, layered

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.animation import FuncAnimation
    from matplotlib.lines import Line2D
    from matplotlib.quiver import Quiver

__all__ = ["ArmsAnimation", "FrameArtists", "animate", "save_animation"]

#: Frames per second of simulated time, the default of ``animate``.
FPS = 25.0
#: Resolution [dots per inch] of ``save_animation``; the figure is 4.45 inches high.
DPI = 80
#: Half-width [m] of the close-up panel, the default of ``animate``.
CLOSE_UP = 0.12
#: How far [m] a trajectory's object centre and contact deflection may lie from what the
#: system's kinematics give for its joint angles before it counts as another system's.
FIT_TOLERANCE = 1e-4
#: The formats ``save_animation`` writes: file suffix -> matplotlib writer.
WRITERS = {".gif": "pillow", ".mp4": "ffmpeg"}


class FrameArtists(NamedTuple):
    """What is drawn of one trajectory in one panel of an ``ArmsAnimation``.

    Attributes:
        leader: the leader's chain (base, joints 2 and 3, tip), a matplotlib Line2D.
        follower: the follower's chain, likewise.
        payload: the object, from the leader's tip to its far end (Line2D).
        reference: the object at its reference pose (Line2D).
        force: the follower's force on the object, an arrow in N at the far end (a Quiver).
    """

    leader: Line2D
    follower: Line2D
    payload: Line2D
    reference: Line2D
    force: Quiver


class _Geometry(NamedTuple):
    """What is drawn of one trajectory, at every sample: positions [m], force [N]."""

    leader: np.ndarray  # (N+1, 4, 2) base, joints 2 and 3, tip
    follower: np.ndarray  # (N+1, 4, 2)
    payload: np.ndarray  # (N+1, 2, 2) the leader's tip, the object's far end
    reference: np.ndarray  # (N+1, 2, 2) the object's ends at its reference pose
    force: np.ndarray  # (N+1, 2) the follower's force on the object
    diverged_step: int  # first rejected sample, or -1


def _trajectories(trajectory) -> list:
    if isinstance(trajectory, Trajectory):
        return [trajectory]
    if (
        isinstance(trajectory, Sequence)
        and not isinstance(trajectory, str)
        and len(trajectory) > 0
        and all(isinstance(tr, Trajectory) for tr in trajectory)
    ):
        return list(trajectory)
    raise ValueError(
        "trajectory must be a Trajectory or a non-empty sequence of them, got "
        f"{type(trajectory).__name__} {trajectory!r:.80}"
    )


def _labels(labels, n: int) -> list[str]:
    if labels is None:
        return ["rollout"] if n == 1 else [f"rollout {i + 1}" for i in range(n)]
    if isinstance(labels, str) or len(labels) != n or not all(isinstance(s, str) for s in labels):
        raise ValueError(f"labels must be {n} string(s), one per trajectory, got {labels!r}")
    return list(labels)


def _sample_times(trajectories, labels) -> np.ndarray:
    """The sample times (N+1,) [s] the trajectories share; every field checked for shape."""
    t0 = None
    for tr, label in zip(trajectories, labels):
        t = np.asarray(tr.t, dtype=np.float64)
        if t.ndim != 1:
            raise ValueError(
                f"trajectory {label!r}: t must be 1-D (one rollout), got shape {t.shape}"
            )
        if t.size == 0:
            raise ValueError(
                f"trajectory {label!r} has no samples (t has shape {t.shape}): "
                "there is no frame to draw"
            )
        for name in ("q_a", "q_b", "wrench", "x_obj", "x_obj_ref"):
            shape = np.shape(getattr(tr, name))
            if shape != (t.size, 3):
                raise ValueError(
                    f"trajectory {label!r}: {name} has shape {shape}, its t needs {(t.size, 3)}"
                )
        if t0 is None:
            t0 = t
        elif not np.array_equal(t, t0):
            raise ValueError(
                f"trajectory {label!r} is sampled at other times than {labels[0]!r} "
                f"({t.size} samples to {t[-1]:g} s, against {t0.size} to {t0[-1]:g} s): "
                "overlaid rollouts need the same scenario"
            )
    return t0


@jax.jit
def _points(system: DualArm, q_a: jax.Array, q_b: jax.Array):
    """Per sample of the joint angles ``q_a``, ``q_b`` (N, 3): the leader's and the
    follower's joint positions (N, 4, 2), the leader's contact point and the object centre
    (N, 2) [m]. One jitted program, since op by op a process's first call is slower."""
    chains = jax.vmap(joint_positions, (None, None, 0))
    return (
        chains(system.leader.lengths, system.leader.base, q_b),
        chains(system.follower.lengths, system.follower.base, q_a),
        jax.vmap(contact_pose, (None, 0))(system, q_b)[:, :2],
        jax.vmap(object_pose, (None, 0))(system, q_b)[:, :2],
    )


def _geometry(system: DualArm, tr: Trajectory, label: str) -> _Geometry:
    """The drawn geometry of ``tr``; ``ValueError`` unless ``tr`` is a rollout of ``system``."""
    arr = lambda x: np.asarray(x, dtype=np.float64)  # noqa: E731
    # The trajectory's own object pose and wrench must be those of this system's geometry.
    leader, follower, far_end, centre = map(arr, _points(system, tr.q_a, tr.q_b))
    misses = {
        "x_obj (the object centre)": centre - arr(tr.x_obj)[:, :2],
        "wrench / K_pp (the contact deflection)": follower[:, -1]
        - far_end
        - arr(tr.wrench)[:, :2] / arr(system.K_pp)[:2],
    }
    for what, miss in misses.items():
        bad = ~(np.linalg.norm(miss, axis=1) <= FIT_TOLERANCE)  # (NaN is bad)
        if bad.any():
            k = int(np.argmax(bad))
            raise ValueError(
                f"trajectory {label!r} is not a rollout of this system: at sample {k}, its "
                f"{what} is {1e3 * np.linalg.norm(miss[k]):.4g} mm from what the system's "
                f"kinematics give for its joint angles (tolerance {1e3 * FIT_TOLERANCE:g} mm)"
            )
    ref = arr(tr.x_obj_ref)
    half = 0.5 * float(system.payload.length) * np.stack([np.cos(ref[:, 2]), np.sin(ref[:, 2])], 1)
    diverged = bool(np.asarray(tr.diverged))
    return _Geometry(
        leader=leader,
        follower=follower,
        payload=np.stack([leader[:, -1], far_end], axis=1),
        reference=np.stack([ref[:, :2] - half, ref[:, :2] + half], axis=1),
        force=arr(tr.wrench)[:, :2],
        diverged_step=int(np.asarray(tr.diverged_step)) if diverged else -1,
    )


def _frame_samples(t: np.ndarray, fps: float) -> tuple[np.ndarray, float]:
    """Sample indices, one every ``1 / fps`` s of ``t`` (and the last), and the frame rate
    [1/s] that plays them in real time."""
    if t.size == 1:
        return np.zeros(1, dtype=int), fps
    dt = (t[-1] - t[0]) / (t.size - 1)
    stride = max(1, int(round(1.0 / (fps * dt))))
    samples = np.arange(0, t.size, stride)
    if samples[-1] != t.size - 1:
        samples = np.append(samples, t.size - 1)
    return samples, 1.0 / (stride * dt)


def _nice(value: float) -> float:
    """The largest 1, 2 or 5 x 10^k that is <= ``value`` (> 0)."""
    power = 10.0 ** np.floor(np.log10(value))
    return max(m * power for m in (1.0, 2.0, 5.0) if m * power <= value * (1 + 1e-12))


def _figure(aspect: float):
    """A Figure (no pyplot, no layout engine: it would lay out every frame again) with the
    workspace panel, of width / height ``aspect``, beside a square close-up. Returns
    (figure, (workspace axes, close-up axes))."""
    from matplotlib.figure import Figure

    left, gap, right, bottom, top, height = 0.75, 0.95, 0.2, 0.55, 0.7, 3.2  # [in]
    width = left + aspect * height + gap + height + right
    figure = Figure(figsize=(width, bottom + height + top))
    size = np.array([width, bottom + height + top])
    world = figure.add_axes([left, bottom, aspect * height, height] / np.tile(size, 2))
    near = figure.add_axes([width - right - height, bottom, height, height] / np.tile(size, 2))
    return figure, (world, near)


class ArmsAnimation:
    """Frames of one or more rollouts of one system, made by ``animate``.

    ``draw`` draws a sample; ``func_animation`` is the matplotlib animation
    (``.to_jshtml()`` shows it in a notebook).

    Attributes:
        figure: the matplotlib Figure.
        panels: its two axes: ``panels[0]`` the workspace, ``panels[1]`` the close-up.
        t: the sample times, shape (N + 1,) [s].
        samples: the sample each frame shows, shape (n_frames,).
        fps: frames per second of playback (real time).
        labels: one name per trajectory.
        close_up: the half-width of the close-up panel [m].
        artists: ``artists[p][i]``, the ``FrameArtists`` of trajectory i in panel p.

    Args:
        geometry: what is drawn of each trajectory at every sample (made by ``animate``).
        t: the sample times, shape (N + 1,) [s].
        labels: one name per trajectory.
        fps: frames per second of simulated time, > 0.
        close_up: the half-width of the close-up panel [m].
        title: the figure's title, or None for the default.
    """

    def __init__(self, geometry: list[_Geometry], t, labels, fps: float, close_up, title):
        self.t, self.labels, self.close_up = t, labels, close_up
        self.samples, self.fps = _frame_samples(t, fps)
        self._geometry = geometry
        shown = np.concatenate(
            [np.concatenate([g.leader, g.follower, g.reference], 1)[self.samples] for g in geometry]
        ).reshape(-1, 2)
        low, high = shown.min(0), shown.max(0)
        pad = 0.08 * (high - low).max()
        low, high = low - (pad, 2 * pad), high + (pad, 3.5 * pad)  # room for legend, clock
        self.figure, self.panels = _figure((high[0] - low[0]) / (high[1] - low[1]))
        world, near = self.panels
        world.set_xlim(low[0], high[0])
        world.set_ylim(low[1], high[1])
        # Force scales [N]: in the workspace the largest force (the preload, say) is drawn
        # 12 % of the panel wide; in the close-up the 90th percentile is drawn 17.5 % wide,
        # so that the small forces of regulation show (larger ones run out of the panel).
        force = np.concatenate([np.linalg.norm(g.force, axis=1) for g in geometry])
        scales = (force.max(), np.percentile(force, 90))
        panels = ((world, 0.12, high[0] - low[0]), (near, 0.175, 2 * close_up))  # [m] wide
        self.artists = tuple(
            self._panel(ax, scale if scale > 0 else 1.0, share, width)
            for (ax, share, width), scale in zip(panels, scales)
        )
        for name, chain in (
            ("leader (b)", geometry[0].leader),
            ("follower (a)", geometry[0].follower),
        ):
            world.plot(*chain[0, 0], "ks", ms=9, zorder=6)  # the base
            world.annotate(
                name,
                chain[0, 0],
                xytext=(0, -10),
                textcoords="offset points",
                ha="center",
                va="top",
            )
        handles = [panel.leader for panel in self.artists[0]] + [self.artists[0][0].reference]
        world.legend(handles=handles, loc="upper right", fontsize="small", framealpha=0.9)
        world.set_title("workspace")
        near.set_title(f"close-up: ±{1e3 * close_up:g} mm about the reference")
        for ax in self.panels:
            ax.update_datalim(shown)  # (what is drawn; the scale bars size themselves by it)
            ax.set_aspect("equal", adjustable="box")
            ax.set_xlabel("x [m]")
            ax.set_ylabel("y [m]")
            ax.grid(True, alpha=0.3)
        self.clock = world.text(
            0.015, 0.97, "", transform=world.transAxes, va="top", family="monospace"
        )
        self.status = world.text(
            0.015, 0.88, "", transform=world.transAxes, va="top", color="crimson"
        )
        self.figure.suptitle(title or "Cooperating arms: leader (b) holds the object")
        self.draw(int(self.samples[0]))

    def _panel(self, ax, scale: float, share: float, width: float) -> tuple[FrameArtists, ...]:
        """Empty artists of every trajectory in ``ax`` (``width`` [m] wide), a force of
        ``scale`` [N] drawn ``share`` of it long, and a scale bar of a round number of N."""
        newtons_per_metre, key = scale / (share * width), _nice(scale)
        artists = []
        for i, label in enumerate(self.labels):
            colour, ls = f"C{i % 10}", ("-", "--", ":", "-.")[i % 4]
            one = dict(color=colour, ls=ls, lw=2.2, marker="o", ms=5, mfc="white", zorder=3)
            leader = ax.plot([], [], label=label, **one)[0]
            follower = ax.plot([], [], **one)[0]
            payload = ax.plot([], [], color=colour, lw=6, solid_capstyle="butt", zorder=5)[0]
            reference = ax.plot(
                [], [], color="0.45", lw=10, alpha=0.35, solid_capstyle="butt", zorder=2
            )[0]
            if i == 0:
                reference.set_label("object reference")
            force = ax.quiver(
                [0.0],
                [0.0],
                [0.0],
                [0.0],
                angles="xy",
                scale_units="xy",
                scale=newtons_per_metre,
                color="crimson" if len(self.labels) == 1 else colour,
                width=0.008,
                zorder=7,
            )
            artists.append(FrameArtists(leader, follower, payload, reference, force))
        ax.quiverkey(  # (its arrow ends at X)
            artists[0].force, 0.03 + share * key / scale, 0.06, key, f"{key:g} N force on the object",
            labelpos="E", coordinates="axes", fontproperties={"size": "small"},
        )  # fmt: skip
        return tuple(artists)

    def draw(self, k: int) -> list:
        """Draw one sample of the trajectories (any sample, not only a frame's).

        Args:
            k: the sample's index, in [0, N].

        Returns:
            The artists that changed (a list).
        """
        k = int(k)
        changed = [self.clock, self.status]
        for panel in self.artists:
            for g, a in zip(self._geometry, panel):
                a.leader.set_data(*g.leader[k].T)
                a.follower.set_data(*g.follower[k].T)
                a.payload.set_data(*g.payload[k].T)
                a.reference.set_data(*g.reference[k].T)
                a.force.set_offsets(g.payload[k, 1:])
                a.force.set_UVC(*g.force[k])
                changed += list(a)
        cx, cy = self._geometry[0].reference[k].mean(axis=0)
        self.panels[1].set_xlim(cx - self.close_up, cx + self.close_up)
        self.panels[1].set_ylim(cy - self.close_up, cy + self.close_up)
        self.clock.set_text(f"t = {self.t[k]:.2f} s")
        self.status.set_text(
            "\n".join(
                f"{label}: diverged at t = {self.t[g.diverged_step]:.3f} s (frozen since)"
                for label, g in zip(self.labels, self._geometry)
                if 0 <= g.diverged_step <= k
            )
        )
        return changed

    def func_animation(self) -> FuncAnimation:
        """The matplotlib animation of these frames.

        Returns:
            A matplotlib ``FuncAnimation`` (``save``, ``to_jshtml``, ...).
        """
        from matplotlib.animation import FuncAnimation

        return FuncAnimation(
            self.figure,
            self.draw,
            frames=self.samples,
            interval=1e3 / self.fps,
            cache_frame_data=False,
        )


def animate(
    system: DualArm,
    trajectory,
    *,
    labels: Sequence[str] | None = None,
    fps: float = FPS,
    close_up: float = CLOSE_UP,
    title: str | None = None,
) -> ArmsAnimation:
    """An animation of one rollout, or of several overlaid, one frame every ``1 / fps`` s.

    Trajectory i is drawn in colour Ci, the first solid, the others dashed; the frames play
    in real time. Forces are drawn to scale in each panel, with a scale bar in N: in the
    workspace the largest is 12 % of its width long, in the close-up the 90th percentile of
    the force is 17.5 % (larger ones run out of it). Write it with ``save_animation``.

    Args:
        system: the system the trajectories are rollouts of (a [`DualArm`][dajax.DualArm]).
        trajectory: a [`Trajectory`][dajax.Trajectory], or a non-empty sequence of them sampled at
            the same times.
        labels: one name per trajectory, for the legend; default "rollout", or "rollout i"
            for several.
        fps: frames per second of simulated time, > 0.
        close_up: the half-width of the close-up panel, > 0 [m].
        title: the figure's title; default "Cooperating arms: leader (b) holds the object".

    Returns:
        The ``ArmsAnimation``.

    Raises:
        ValueError: naming the bad value: a system that is not a DualArm, not a trajectory,
            no samples, overlaid trajectories sampled at other times, a trajectory whose
            object pose or wrench does not fit ``system``'s kinematics (a rollout of another
            system), labels not one string per trajectory, or ``fps`` or ``close_up`` not a
            number > 0.
    """
    check_type("system", system, DualArm)
    trajectories = _trajectories(trajectory)
    labels = _labels(labels, len(trajectories))
    fps = check_number("fps", fps, low=0, strict=True)
    close_up = check_number("close_up", close_up, low=0, strict=True)
    t = _sample_times(trajectories, labels)
    geometry = [_geometry(system, tr, label) for tr, label in zip(trajectories, labels)]
    return ArmsAnimation(geometry, t, labels, fps, close_up, title)


def save_animation(animation: ArmsAnimation, path, *, dpi: float = DPI) -> Path:
    """Write an animation to a GIF or, when ffmpeg is installed, an MP4 file, by the suffix.

    The file is written under a temporary name in the same folder and moved into place with
    ``os.replace``: ``path`` holds the old file or the whole new one, never a part, and a
    failed write leaves nothing behind. Only what changes from frame to frame is drawn
    again (the rest is drawn once and blended in), and a GIF's frames share one palette:
    a 3 s rollout's 76 frames take about 2 s on two cores, rather than 12.

    Args:
        animation: the ``ArmsAnimation`` (from ``animate``).
        path: the file to write, ending in ``.gif`` or ``.mp4``.
        dpi: the resolution [dots per inch].

    Returns:
        ``path``, as a Path.

    Raises:
        ValueError: if ``animation`` is not an ArmsAnimation, the suffix is neither
            ``.gif`` nor ``.mp4``, or its writer (Pillow, ffmpeg) is not installed.
    """
    from matplotlib import animation as mpl_animation

    if not isinstance(animation, ArmsAnimation):
        raise ValueError(
            f"animation must be an ArmsAnimation (from animate), got {type(animation).__name__}"
        )
    path = Path(path)
    writer = WRITERS.get(path.suffix.lower())
    if writer is None:
        raise ValueError(
            f"{path}: an animation is written as {' or '.join(WRITERS)}, by the file's suffix"
        )
    if not mpl_animation.writers.is_available(writer):
        raise ValueError(f"{path}: writing {path.suffix} needs {writer}, which is not installed")
    # Each frame is composed of layers drawn once (_movie.layered): only what ``draw``
    # changes is drawn again, and the close-up's axes, whose limits follow the reference.
    near = animation.panels[1]
    moving = [a for panel in animation.artists for fa in panel for a in fa]
    moving += [animation.clock, animation.status]
    with (
        atomic_path(path, suffix=".tmp" + path.suffix) as tmp,
        layered(animation.figure, moving, [near.xaxis, near.yaxis], dpi=dpi),
    ):
        kind = gif_writer() if writer == "pillow" else mpl_animation.writers[writer]
        animation.func_animation().save(tmp, writer=kind(fps=animation.fps), dpi=dpi)
    return path
