"""dajax.pictures.animate and save_animation, and ``dajax animate``: every frame draws the
library's kinematics of its sample, files are written atomically, and the command line writes
the GIFs (tune and simulate too, unless told not to). Bad input: tests/test_bad_input.py."""

import json
from io import BytesIO

import jax
import numpy as np
import pytest
from matplotlib import animation as mpl_animation
from matplotlib.quiver import QuiverKey
from PIL import Image, ImageSequence

import dajax
from dajax import pictures as plot
from dajax.model.dynamics import contact_pose, object_pose
from dajax.model.kinematics import end_pose
from dajax.pictures._movie import layered

SCHEME = "force_position"
SYSTEM = dajax.paper_system(SCHEME)
# (the settings of `dajax simulate --horizon 0.3`: its compiled rollout is reused)
SCENARIO = dajax.paper_scenario(horizon=0.3, motion_time=0.3)
# 0.3 s at dt = 1 ms and 25 frames/s: every 40th of the 301 samples, and the last
FRAMES = [*range(0, 301, 40), 300]
REACH = 3.0  # [m], the size of the scene: the tolerance of positions is relative to it


@pytest.fixture(scope="module")
def rollouts():
    return {
        case: dajax.rollout(SYSTEM, dajax.paper_gains(case, SCHEME), SCENARIO, SCHEME)
        for case in ("critical", "underdamped")
    }


def _points(line) -> np.ndarray:
    return np.column_stack(line.get_data())


def _chain(arm, q) -> np.ndarray:
    """Base, joints 2 and 3 and tip of ``arm`` at ``q``, as ends of the partial chains."""
    ends = [end_pose(arm.lengths[:j], arm.base, q[:j])[:2] for j in (1, 2, 3)]
    return np.array([arm.base, *ends])


def _assert_frame(anim, trajectories, k, atol):
    for panel in anim.artists:
        for tr, a in zip(trajectories, panel):
            q_a, q_b = tr.q_a[k], tr.q_b[k]
            np.testing.assert_allclose(_points(a.leader), _chain(SYSTEM.leader, q_b), atol=atol)
            np.testing.assert_allclose(_points(a.follower), _chain(SYSTEM.follower, q_a), atol=atol)
            payload = _points(a.payload)  # from the leader's tip to the contact point
            np.testing.assert_allclose(payload[0], _chain(SYSTEM.leader, q_b)[-1], atol=atol)
            np.testing.assert_allclose(payload[1], contact_pose(SYSTEM, q_b)[:2], atol=atol)
            np.testing.assert_allclose(payload.mean(0), object_pose(SYSTEM, q_b)[:2], atol=atol)
            ghost = _points(a.reference)  # the object at its reference pose
            np.testing.assert_allclose(ghost.mean(0), tr.x_obj_ref[k, :2], atol=atol)
            d = ghost[1] - ghost[0]
            np.testing.assert_allclose(np.hypot(*d), SYSTEM.payload.length, atol=atol)
            np.testing.assert_allclose(np.arctan2(d[1], d[0]), tr.x_obj_ref[k, 2], atol=1e-6)
            # The force on the object [N], drawn from the contact point.
            np.testing.assert_allclose(a.force.get_offsets()[0], payload[1], atol=atol)
            np.testing.assert_allclose([a.force.U[0], a.force.V[0]], tr.wrench[k, :2], atol=atol)


def test_each_frame_draws_the_kinematics_of_its_sample(rollouts):
    trajectories = [rollouts["critical"], rollouts["underdamped"]]
    anim = plot.animate(SYSTEM, trajectories, labels=["critical", "underdamped"])
    assert list(anim.samples) == FRAMES and anim.fps == pytest.approx(25.0)
    assert len(anim.artists) == 2 and all(len(panel) == 2 for panel in anim.artists)
    for k in (0, 137, 300):  # any sample, not only a frame's
        anim.draw(k)
        _assert_frame(anim, trajectories, k, atol=1e-12 * REACH)
        assert anim.clock.get_text() == f"t = {float(trajectories[0].t[k]):.2f} s"
        # The close-up is centred on the reference.
        near = anim.panels[1]
        centre = np.mean([near.get_xlim(), near.get_ylim()], axis=1)
        np.testing.assert_allclose(centre, trajectories[0].x_obj_ref[k, :2], atol=1e-12)
    legend = [t.get_text() for t in anim.panels[0].get_legend().get_texts()]
    assert legend == ["critical", "underdamped", "object reference"]


@pytest.mark.slow
def test_the_force_arrows_are_to_scale_and_each_panel_has_a_scale_bar(rollouts):
    tr = rollouts["critical"]
    anim = plot.animate(SYSTEM, tr)
    force = np.linalg.norm(np.asarray(tr.wrench)[:, :2], axis=1)  # [N]
    # the workspace draws the largest force 12 % of its width long; the close-up the 90th
    # percentile 17.5 % (so that the small forces after the preload's transient show)
    for ax, (a,), scale, share in zip(
        anim.panels, anim.artists, (force.max(), np.percentile(force, 90)), (0.12, 0.175)
    ):
        assert a.force.scale_units == "xy" and a.force.angles == "xy"  # in N per m of arrow
        width = np.diff(ax.get_xlim())[0]
        np.testing.assert_allclose(scale / a.force.scale, share * width, rtol=1e-12)
        (key,) = [x for x in ax.artists if isinstance(x, QuiverKey)]
        assert key.Q is a.force  # the scale bar is drawn at the arrows' own scale
        assert key.U <= scale < 2.5 * key.U  # a round number: 1, 2 or 5 times a power of ten
        assert np.isclose(key.U / 10 ** np.floor(np.log10(key.U)), (1, 2, 5)).any()
        assert key.text.get_text() == f"{key.U:g} N force on the object"


@pytest.mark.slow
def test_a_diverged_rollout_says_so_once_it_has():
    gains = dajax.Gains.from_damping(
        (10.0, 1.0), (20.0, 1.0), scheme="force_position"
    )  # diverges at t = 0.353 s
    tr = dajax.rollout(SYSTEM, gains, dajax.paper_scenario(), SCHEME)
    step = int(tr.diverged_step)
    assert bool(tr.diverged) and step > 0
    anim = plot.animate(SYSTEM, tr, labels=["slow follower"])
    anim.draw(step - 1)
    assert anim.status.get_text() == ""
    anim.draw(step + 100)  # frozen since: still the state of the last accepted sample
    assert (
        anim.status.get_text()
        == f"slow follower: diverged at t = {step / 1e3:.3f} s (frozen since)"
    )
    _assert_frame(anim, [tr], step + 100, atol=1e-12 * REACH)


@pytest.mark.slow
def test_float32_rollouts_animate():
    with jax.enable_x64(False):
        system, scenario = (
            dajax.paper_system(SCHEME),
            dajax.paper_scenario(horizon=0.3, motion_time=0.3),
        )
        tr = dajax.rollout(system, dajax.paper_gains("critical", SCHEME), scenario, SCHEME)
        assert tr.q_a.dtype == np.float32
        anim = plot.animate(system, tr)
        anim.draw(200)
        (a,) = anim.artists[0]
        np.testing.assert_allclose(
            _points(a.leader), _chain(system.leader, tr.q_b[200]), atol=1e-6 * REACH
        )


def _frames(path) -> int:
    with Image.open(path) as image:
        assert image.format == "GIF"
        return image.n_frames


@pytest.mark.slow
def test_save_animation_writes_a_whole_gif_and_leaves_nothing_else(tmp_path, rollouts):
    anim = plot.animate(SYSTEM, rollouts["critical"])
    path = plot.save_animation(anim, tmp_path / "run" / "a.gif")
    assert path == tmp_path / "run" / "a.gif"
    assert _frames(path) == len(FRAMES)
    with Image.open(path) as image:
        assert image.info["duration"] == 40  # [ms]: 25 frames/s, the simulated time's pace
    assert [p.name for p in path.parent.iterdir()] == ["a.gif"]  # no temporary file left


def _whole_draw(anim, k, size) -> np.ndarray:
    """Sample k's frame as matplotlib draws the whole figure (RGB, rows top down)."""
    anim.draw(k)
    buf = BytesIO()
    anim.figure.savefig(buf, format="rgba", dpi=plot.animation.DPI)
    return np.frombuffer(buf.getvalue(), np.uint8).reshape(size[1], size[0], 4)[..., :3]


@pytest.mark.slow
def test_each_frame_of_the_gif_is_the_whole_draw_of_its_sample(tmp_path, rollouts):
    # save_animation draws the unchanging parts once and blends them in (the close-up's
    # axes, whose view follows the reference, shifted by whole pixels), and writes the GIF
    # on one palette: each frame is still the figure drawn whole, to the eye.
    anim = plot.animate(SYSTEM, [rollouts["critical"], rollouts["underdamped"]])
    canvas, dpi = anim.figure.canvas, anim.figure.dpi
    path = plot.save_animation(anim, tmp_path / "a.gif")
    assert anim.figure.canvas is canvas and anim.figure.dpi == dpi  # (put back)
    with Image.open(path) as image:
        gif = [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(image)]
        size = image.size
    assert len(gif) == len(FRAMES)
    for frame, k in zip(gif, FRAMES):
        miss = np.abs(frame.astype(int) - _whole_draw(anim, k, size)).max(axis=-1)
        assert miss.mean() < 0.5 and (miss > 32).mean() < 5e-3, (k, miss.mean())
        assert (frame[0, 0] == 255).all()  # (the white stays white)


@pytest.mark.slow
def test_a_layered_print_is_the_whole_draw_until_the_view_moves(rollouts):
    anim = plot.animate(SYSTEM, rollouts["critical"])
    near = anim.panels[1]
    size = (int(anim.figure.get_figwidth() * 80), int(anim.figure.get_figheight() * 80))
    whole = {k: _whole_draw(anim, k, size) for k in (0, 120)}
    moving = [a for panel in anim.artists for fa in panel for a in fa]
    with layered(anim.figure, [*moving, anim.clock, anim.status], [near.xaxis, near.yaxis], 80):
        layers = [_whole_draw(anim, k, size) for k in (0, 120)]
    # the first frame's layers are drawn at its view: only the blends' rounding differs
    assert np.abs(layers[0].astype(int) - whole[0]).max() <= 1
    # later the close-up's ticks are its first image shifted by whole pixels: a pixel off
    shifted = [np.roll(whole[120], dx, axis=1) for dx in (-1, 0, 1)]
    miss = np.min([np.abs(layers[1].astype(int) - s).max(axis=-1) for s in shifted], axis=0)
    assert (miss > 8).mean() < 1e-3


@pytest.mark.slow
def test_a_failing_writer_leaves_no_part_and_the_old_file_whole(tmp_path, rollouts, monkeypatch):
    anim = plot.animate(SYSTEM, rollouts["critical"])
    grab = mpl_animation.PillowWriter.grab_frame
    frames = []

    def fail_on_the_third_frame(self, **kwargs):
        frames.append(1)
        if len(frames) == 3:
            raise OSError("no space left on device")
        grab(self, **kwargs)

    monkeypatch.setattr(mpl_animation.PillowWriter, "grab_frame", fail_on_the_third_frame)
    old = tmp_path / "old.gif"
    old.write_bytes(b"the old animation")
    for path in (old, tmp_path / "new.gif"):
        frames.clear()
        with pytest.raises(OSError, match="no space left"):
            plot.save_animation(anim, path)
        assert len(frames) == 3  # it failed part-way
    assert old.read_bytes() == b"the old animation"
    assert [p.name for p in tmp_path.iterdir()] == ["old.gif"]


@pytest.mark.slow
def test_mp4_is_written_with_ffmpeg_and_refused_clearly_without(tmp_path, rollouts):
    anim = plot.animate(SYSTEM, rollouts["critical"])
    path = tmp_path / "a.mp4"
    if mpl_animation.writers.is_available("ffmpeg"):
        plot.save_animation(anim, path)
        assert path.read_bytes()[4:8] == b"ftyp"
    else:
        with pytest.raises(ValueError, match=r"a.mp4: writing .mp4 needs ffmpeg"):
            plot.save_animation(anim, path)
        assert not path.exists()


def _written(gif) -> list[str]:
    """What the command line says it wrote: the GIF, and its MP4 where ffmpeg is installed."""
    mp4 = [str(gif.with_suffix(".mp4"))] if mpl_animation.writers.is_available("ffmpeg") else []
    return [str(gif), *mp4]


@pytest.mark.slow
def test_dajax_animate_writes_a_preset_and_gains_against_it(tmp_path, run_cli):
    gains = tmp_path / "mine.json"
    gains.write_text(json.dumps(dajax.paper_gains("underdamped", SCHEME).to_dict()))
    proc = run_cli(
        "animate",
        "--horizon",
        0.3,
        "--motion-time",
        0.3,
        "--gains",
        gains,
        "--out",
        tmp_path / "out",
    )
    assert proc.returncode == 0, proc.stderr
    path = tmp_path / "out" / "animation_force_position-critical-vs-mine.gif"
    assert proc.stdout.splitlines() == _written(path)
    assert _frames(path) == len(FRAMES)


@pytest.mark.slow
def test_simulate_animates_unless_told_not_to_and_animate_remakes_it(tmp_path, run_cli):
    args = ("simulate", "--case", "critical", "--horizon", 0.3, "--motion-time", 0.3)
    assert run_cli(*args, "--out", tmp_path / "a").returncode == 0
    assert run_cli(*args, "--out", tmp_path / "b", "--no-animation").returncode == 0
    assert _frames(tmp_path / "a" / "animation.gif") == len(FRAMES)
    assert not list((tmp_path / "b").glob("animation*"))
    proc = run_cli("animate", tmp_path / "b")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == _written(tmp_path / "b" / "animation.gif")
    # what `dajax animate RUN` draws is what the run drew
    assert (tmp_path / "b" / "animation.gif").read_bytes() == (
        tmp_path / "a" / "animation.gif"
    ).read_bytes()


@pytest.mark.slow
def test_animate_of_a_tune_run_overlays_the_preset_and_the_tuned_gains(tmp_path, run_cli):
    out = tmp_path / "tune"
    # (the settings of tests/test_cli.py's tune: its compiled step is reused)
    proc = run_cli(
        "tune", "--horizon", 0.1, "--motion-time", 0.1, "--optimizer", "adam", "--steps", 2, "--preset", "critical",
        "--schemes", SCHEME, "--out", out, "--quiet", "--no-animation",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert not list(out.glob("animation*"))
    proc = run_cli("animate", out, "--out", tmp_path / "anim")
    assert proc.returncode == 0, proc.stderr
    path = tmp_path / "anim" / "animation_force_position-critical.gif"
    assert proc.stdout.splitlines() == _written(path)
    assert _frames(path) == 4  # 0.1 s: samples 0, 40, 80 and the last, 100
