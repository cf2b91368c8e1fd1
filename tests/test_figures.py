"""Figures and videos (issue 15, item 6): the evaluation figure (title with the mission, variant,
episodes and seeds, units on the axes, NSB apart from the zero residual, medians with IQR bands,
intervals on the collision bars), the learning curve, the demo figure, and the env frames'
overlay (time, task errors), trails and obstacle safety zones. The single envs are B = 1 views of
the batched env: their sim's metrics and ball position are batched, env 0 is the view's."""

from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

pytest.importorskip("matplotlib")

from nsb_gym.training.evaluate import (  # noqa: E402
    Episode,
    _figure,
    aggregate,
    evaluation_figure,
    figure_title,
    seed_text,
)

SEEDS = list(range(100_000, 100_005))


def _episodes():
    """Synthetic episodes: NSB and the zero residual identical, one NSB seed an outlier."""
    t = np.arange(1, 31) * 0.1
    eps = []
    for m, scale in (("nsb", 1.0), ("zero_residual", 1.0), ("layered", 2.0)):
        for i, s in enumerate(SEEDS):
            e = Episode(m, s)
            bad = 100.0 if i == 4 else 1.0  # one seed dominates the mean
            for k, tk in enumerate(t):
                e.times.append(float(tk))
                e.rewards.append(-0.1 * scale * bad)
                e.errors.append({"obstacle": 0.0, "barycenter": scale * bad * np.exp(-tk) + 0.01,
                                 "formation": 0.1})
                e.success.append(k > 20)
                e.min_sep.append(0.05)
            e.collisions = [0, 0, 1, 0, 9][i] if m == "layered" else 0
            eps.append(e)
    return eps


def _fig(primary=None):
    eps = _episodes()
    summary = aggregate([e.metrics() for e in eps])
    title = figure_title("nsb_gym/RigidFormation-v0", {"variant": "drift"}, SEEDS)
    return eps, summary, evaluation_figure(eps, summary, title, primary)


def test_seed_text_and_title():
    assert seed_text([5, 0, 1, 2, 7, 8]) == "0-2, 5, 7-8"
    assert figure_title("nsb_gym/RigidFormation-v0", {"variant": "drift"}, SEEDS) == \
        "rigid_formation (drift), 5 episodes, seeds 100000-100004"
    # no variant given: the mission's default is named
    assert figure_title("nsb_gym/RigidFormation-v0", {}, [3]) == \
        "rigid_formation (open), 1 episode, seed 3"


def test_evaluation_figure_title_and_units_on_every_axis():
    _, _, fig = _fig()
    title = fig._suptitle.get_text()
    for part in ("rigid_formation", "drift", "5 episodes", "100000-100004"):
        assert part in title
    axes = fig.axes
    assert len(axes) == 3
    for ax in axes:
        assert ax.get_xlabel() and ax.get_ylabel() and ax.get_title()
    assert "dimensionless" in axes[0].get_ylabel()
    assert axes[1].get_xlabel() == "t [s]" and axes[1].get_ylabel() == "barycenter error [m]"
    assert "[count]" in axes[2].get_ylabel()


def test_nsb_and_zero_residual_lines_differ_and_show_medians_with_iqr_bands():
    eps, _, fig = _fig()
    ax = fig.axes[1]
    lines = {ln.get_label().split(" ")[0]: ln for ln in ax.get_lines()}
    nsb, zero = lines["nsb"], lines["zero_residual"]
    assert nsb.get_color() != zero.get_color()
    assert nsb.get_linestyle() != zero.get_linestyle()
    assert nsb.get_marker() != zero.get_marker()
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(s.startswith("nsb ") for s in legend)
    assert any(s.startswith("zero_residual") for s in legend)
    # the plotted value is the median over the seeds, not the outlier-dominated mean
    v = np.array([[r["barycenter"] for r in e.errors] for e in eps if e.method == "nsb"])
    np.testing.assert_allclose(nsb.get_ydata(), np.median(v, axis=0))
    assert not np.allclose(nsb.get_ydata(), v.mean(axis=0))
    assert len(ax.collections) == 3  # one IQR band per method
    band = ax.collections[0].get_paths()[0].vertices[:, 1]
    assert band.max() == pytest.approx(np.percentile(v, 75, axis=0).max())
    # the return panel is a box plot (median and IQR) by method
    assert len([p for p in fig.axes[0].patches]) == 3


def test_collision_bars_carry_their_t_intervals():
    _, summary, fig = _fig()
    ax = fig.axes[2]
    from matplotlib.container import BarContainer

    bars = next(c for c in ax.containers if isinstance(c, BarContainer))
    assert len(bars) == 3 and bars.errorbar is not None, "collision bars without error bars"
    lay = next(d for d in summary if d["method"] == "layered")
    assert lay["collisions_mean"] == pytest.approx(2.0)
    segs = bars.errorbar.lines[2][0].get_segments()
    lo, hi = segs[2][:, 1]  # the layered bar's whisker, clipped at 0 below
    assert hi == pytest.approx(lay["collisions_mean"] + lay["collisions_ci95"])
    assert lo == pytest.approx(max(0.0, lay["collisions_mean"] - lay["collisions_ci95"]))
    assert "95 %" in ax.get_title()


def test_figure_file_is_written(tmp_path):
    eps = _episodes()
    summary = aggregate([e.metrics() for e in eps])
    path = tmp_path / "figure.png"
    _figure(str(path), eps, summary, "t", "barycenter")
    assert path.stat().st_size > 10_000


def test_learning_curve_figure():
    from nsb_gym.training.curves import curve_figure

    table = [(1000.0 * (i + 1), -60 + i, -50 + i, -40 + i, 8) for i in range(10)]
    nsb = np.array([-30.0] * 15 + [-3000.0])  # one bad seed: the mean would be far off
    spec = {"env": "nsb_gym/RigidFormation-v0", "env_kwargs": {"variant": "drift"},
            "multiagent": True}
    ev = (np.array([2000, 4000]), np.array([[-50.0, -45, -40, -900], [-40, -35, -30, -20]]))
    fig = curve_figure(table, spec, {"nsb": nsb, "nsb_open": nsb + 10}, "open", ev)
    ax = fig.axes[0]
    assert "(count)" in ax.get_xlabel() and "dimensionless" in ax.get_ylabel()
    ref = next(ln for ln in ax.get_lines() if ln.get_label().startswith("NSB expert"))
    assert ref.get_ydata()[0] == pytest.approx(-30.0)  # the median
    train = next(ln for ln in ax.get_lines() if ln.get_label() == "training episodes, median")
    assert (ref.get_color(), ref.get_linestyle()) != (train.get_color(), train.get_linestyle())
    evl = next(c for c in ax.containers if "evaluation" in c.get_label())
    np.testing.assert_allclose(evl.lines[0].get_ydata(), [-47.5, -32.5])  # medians


def test_demo_figure_has_units_on_its_axes(tmp_path):
    from nsb_gym.demo import plot_trace, run_expert

    tr = run_expert("rigid_formation", duration=1.0, record_every=0, progress=False)
    fig = plot_trace(tr, str(tmp_path / "d.png"), title="rigid_formation (open), nsb, seed 0")
    shown = [a for a in fig.axes if a.axison]
    assert len(shown) >= 3
    for a in shown:
        assert "[" in a.get_xlabel() and a.get_ylabel(), (a.get_title(), a.get_ylabel())
    errs = next(a for a in shown if a.get_title().startswith("d)"))
    assert all("[" in t.get_text() for t in errs.get_legend().get_texts())


def test_demo_paths_keep_each_robot_in_its_slot_through_a_loss(tmp_path):
    """Issue 25's newcomer review: the escort's lost robot (13 s to 17 s) made the paths panel
    draw a straight line across its absence, and the other robots' paths shifted a slot. The
    trace keeps every slot (NaN while out of the arena); the figure marks the loss and return,
    and names its obstacles, starts, ends and robots."""
    from nsb_gym.demo import plot_trace, run_expert

    tr = run_expert("escort", duration=20.0, record_every=0, progress=False)
    P = np.array(tr.positions)
    assert P.ndim == 3 and P.shape[1] == 6
    t = np.asarray(tr.times)
    out = np.isnan(P[:, 0, 0])
    assert out.any() and (t[out] > 12.9).all() and (t[out] < 17.1).all()
    assert np.isfinite(P[:, 1:]).all()
    fig = plot_trace(tr, str(tmp_path / "e.png"), title="escort")
    paths = next(a for a in fig.axes if a.get_title().startswith("a)"))
    assert {"start", "end", "barycenter"} <= {x.get_text() for x in paths.get_legend().get_texts()}
    errs = next(a for a in fig.axes if a.get_title().startswith("d)"))
    assert {"robot lost", "robot back"} <= {x.get_text() for x in errs.get_legend().get_texts()}


# ---------------------------------------------------------------------------------------------
# the env frames
# ---------------------------------------------------------------------------------------------
def _env(variant="static_obstacles", seed=3):
    pytest.importorskip("pygame")
    from nsb_gym.envs.registry import load

    env = load("rigid_formation").GymEnv(variant=variant, render_mode="rgb_array", duration=10.0)
    env.reset(seed=seed)
    return env


def test_overlay_is_on_by_default_and_shows_time_and_task_errors():
    from nsb_gym.envs.core.render import Renderer, set_render_options

    env = _env()
    for _ in range(5):
        env.step(env.unwrapped.expert_action())
    r = set_render_options(env)
    seen = []
    panel = r._text_panel
    r._text_panel = lambda lines: (seen.append(list(lines)), panel(lines))
    on = env.render()
    assert seen and seen[-1][0] == "t = 0.5 s"
    errs = env.unwrapped.sim.metrics.env(0)["task_errors"]
    assert seen[-1][1:] == [f"{k}: {round(float(v), 9) + 0.0:.3g} m" for k, v in errs.items()]
    set_render_options(env, overlay=False)
    off = env.render()
    diff = (on != off).any(axis=2)
    assert diff.sum() > 200
    ys, xs = np.nonzero(diff)
    h, w = on.shape[:2]
    # the panel top left, the scale bar bottom left, the legend bottom right
    panel, bar = ys < 100, (ys > h - 30) & (xs < 200)
    legend = (ys > h // 2) & (xs > w // 2)
    assert (panel | bar | legend).all() and panel.any() and bar.any() and legend.any()
    assert xs[panel].max() < 240
    assert Renderer.overlay is True  # the class default is untouched
    env.close()


def test_trails_appear_after_steps_and_restart_at_reset():
    from nsb_gym.envs.core.render import _TRAIL, set_render_options

    with_trail, without = _env(), _env()
    set_render_options(without, trail_seconds=0)
    first = with_trail.render()
    np.testing.assert_array_equal(first, without.render())  # nothing to trail yet
    for _ in range(20):
        for env in (with_trail, without):
            env.step(env.unwrapped.expert_action())
            env.render()
    a, b = with_trail.render(), without.render()
    assert not np.array_equal(a, b)
    trail = (a == _TRAIL).all(axis=2) & ~(b == _TRAIL).all(axis=2)
    assert trail.sum() > 30, "no trail pixels"
    np.testing.assert_array_equal(a, with_trail.render())  # the same state draws the same frame
    with_trail.reset(seed=3)
    np.testing.assert_array_equal(with_trail.render(), first)  # a reset clears the trails


def test_rendering_does_not_change_the_simulation():
    plain, drawn = _env(), _env()
    for _ in range(30):
        o1, r1, *_ = plain.step(plain.unwrapped.expert_action())
        o2, r2, *_ = drawn.step(drawn.unwrapped.expert_action())
        drawn.render()
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2


def test_obstacle_safety_zones_are_drawn_at_d():
    from nsb_gym.envs.core.render import _SAFE_OBST, set_render_options

    env = _env("dynamic_obstacle")
    r = set_render_options(env, overlay=False, trail_seconds=0)
    f = env.render()
    sim = env.unwrapped.sim
    d = env.unwrapped.scenario.levels.closest.safe_distance
    assert d == pytest.approx(env.unwrapped.config.ball_safe_distance)
    ys, xs = np.nonzero((f == _SAFE_OBST).all(axis=2))
    assert xs.size > 50
    cx, cy = r._px(sim.ball_position[0])
    dist = np.hypot(xs - cx, ys - cy)
    near = dist[np.abs(dist - d * r.scale) < 3]
    assert near.size > 0.8 * dist.size  # the zone pixels lie on the circle of radius d
    seg = _env("static_obstacles")
    set_render_options(seg, overlay=False, trail_seconds=0)
    f = seg.render()
    assert (f == _SAFE_OBST).all(axis=2).sum() > 100  # around the segments


def test_batched_and_single_frames_agree_with_trails_and_overlay():
    pytest.importorskip("pygame")
    from nsb_gym.envs.registry import load

    m = load("rigid_formation")
    venv = m.VectorEnv(num_envs=2, variant="static_obstacles", render_mode="rgb_array",
                       duration=10.0)
    venv.reset(seed=0)
    venv.render_env = 1
    single = m.GymEnv(variant="static_obstacles", render_mode="rgb_array", duration=10.0)
    single.reset(seed=1)
    for _ in range(15):
        venv.step(venv.expert_action())
        single.step(single.unwrapped.expert_action())
        a, b = venv.render(), single.render()
    np.testing.assert_array_equal(a, b)
    venv.close()


def test_side_by_side_panels_have_titles():
    """The evaluation's side-by-side GIF: each panel under its title (issue 25)."""
    from nsb_gym.training.evaluate import _titled

    frame = np.full((50, 80, 3), 250, np.uint8)
    out = _titled(frame, "NSB expert")
    assert out.shape == (72, 80, 3)
    np.testing.assert_array_equal(out[22:], frame)
    assert (out[:22] < 100).any()  # the title's dark pixels


def test_the_legend_names_what_the_frame_draws():
    """Issue 25: frames had no legend. With the overlay, a key bottom right lists each kind of
    thing drawn, under the mission's names; ``Renderer.legend = False`` leaves it out."""
    pytest.importorskip("pygame")
    from nsb_gym.envs.core.render import Renderer, set_render_options
    from nsb_gym.envs.registry import load_latest

    seen = {}
    for mission in ("rigid_formation", "manet", "vessel_fleet"):
        env = load_latest(mission).GymEnv(render_mode="rgb_array")
        env.reset(seed=0)
        env.step(env.unwrapped.expert_action())
        r = set_render_options(env)
        legend = r._legend
        r._legend = lambda rows, m=mission: (seen.__setitem__(m, [t for *_, t in rows]),
                                             legend(rows))
        on = env.render()
        r.legend = False
        off = env.render()
        h, w = on.shape[:2]
        ys, xs = np.nonzero((on != off).any(axis=2))
        assert ys.size > 300 and ys.min() > h // 2 and xs.min() > w // 2, mission
        env.close()
    assert {"formation slot", "barycenter goal", "robot", "barycenter"} <= set(seen["rigid_formation"])
    assert {"antenna", "radio link", "virtual chain", "base", "via-point / goal",
            "robot"} <= set(seen["manet"])
    assert {"vessel", "current estimate", "planned barycenter path"} <= set(seen["vessel_fleet"])
    assert "barycenter" not in seen["manet"]  # MANET draws no barycenter
    assert Renderer.legend is True


def test_save_gif_writes_with_and_without_a_progress_bar(tmp_path):
    """``save_gif``'s frames are Pillow's adaptive palettes, with a bar or without one (the
    side-by-side GIF is written without one: ``progress_bar`` then shows nothing)."""
    from PIL import Image

    from nsb_gym.media import progress_bar, save_gif

    frames = [np.full((8, 8, 3), 40 * k, np.uint8) for k in range(3)]
    for desc in (None, "writing"):
        path = save_gif(str(tmp_path / f"{desc}.gif"), frames, 200.0, desc=desc)
        im = Image.open(path)
        assert im.n_frames == 3 and im.info["duration"] == 200
    with progress_bar(3, None) as bar:
        bar.update(1)
    bar.close()
