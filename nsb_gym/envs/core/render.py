"""Pygame renderer (metres to pixels lives here only); deterministic frames.

Draws the arena, static obstacles with their safety zones (the obstacle task's safe distance d
around its points, segments and the ball), the ball, each robot with its heading and safety
circle (half the robots' d), the robots' trails, the barycenter and its target, formation slots
or the circle, and what a mission's ``draw_extras`` / ``draw_state`` add (paths, arrows, text,
hulls, rings, links, a chain, marked robots, a base). The overlay (on by default) is a text panel
with the simulated time and the current task errors (the env's metrics). ``rgb_array`` frames are
(H, W, 3) uint8; ``human`` opens a window (offscreen with ``SDL_VIDEODRIVER=dummy``).

Trails are the robots' positions at the previous ``render()`` calls of the episode within the
last ``trail_seconds`` of simulated time (default: ``trail_periods`` = 50 control periods; a
renderer only sees the states it draws: render every step, as ``RecordVideo`` does, for full
trails). They restart when the simulated time goes back (a reset). Rendering reads the
simulation and never changes it; the same calls give the same frames. Options:
``Renderer(..., overlay=False, trail_seconds=0)``, per env :func:`set_render_options`, or for
every renderer the class attributes ``Renderer.overlay`` and ``Renderer.trail_seconds``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Renderer", "set_render_options"]

_BG, _WALL, _OBST = (250, 250, 247), (60, 60, 60), (40, 90, 200)
_ROBOT, _LOST, _BALL = (220, 120, 30), (170, 170, 170), (190, 210, 40)
_TARGET, _BARY, _SLOT = (210, 30, 30), (20, 20, 20), (120, 160, 120)
_TRAIL, _SAFE_OBST, _PANEL = (240, 185, 135), (230, 150, 150), (255, 255, 255)
_HALF_TURN = np.linspace(0.0, np.pi, 9)  # the half circles of a segment's safety zone
#: the legend's label of each kind of drawn thing (a mission's ``draw_extras`` may rename one,
#: or hide it with "", through its ``"legend"`` entry: {kind: label})
_LEGEND_NAMES = {
    "robot": "robot", "safety": "safety circle (d/2)", "trail": "trail", "obstacle": "obstacle",
    "zone": "obstacle safe distance", "slots": "formation slot", "circle": "circle",
    "ball": "ball", "circles": "comfort zone", "links": "link", "chain": "chain", "path": "path",
    "arrow": "current", "target": "target", "marked": "marked robot", "star": "base",
    "barycenter": "barycenter",
}


def _obstacle_zone(scenario, b, ball):
    """(d, points (k, 2), segments (k, 2, 2)) m of the scenario's closest obstacle level, with
    the ball (if any) as its point, or None (no obstacle task)."""
    task = getattr(getattr(scenario, "levels", None), "closest", None)
    d = getattr(task, "safe_distance", None)
    if not d:
        return None
    seg = np.asarray(task.segments, float)
    seg = seg[b] if seg.ndim == 4 else seg
    if ball is not None:  # the levels track the ball (their point) from the measured snapshot
        pts = np.asarray(ball, float)
    else:
        pts = np.asarray(task.points, float)
        pts = pts[b] if pts.ndim == 3 else pts
    return float(d), pts.reshape(-1, 2), seg.reshape(-1, 2, 2)


def set_render_options(env, overlay=None, trail_seconds=None):
    """Set the overlay (time and task errors) and the trail length (s, 0: none) of the renderer
    of ``env`` (an nsb_gym env or a wrapper of one, reset, with a render mode); returns the
    :class:`Renderer`. ``None`` keeps a setting. The first call draws a frame (to make the
    renderer)."""
    obj = getattr(env, "unwrapped", env)
    while not hasattr(obj, "_renderer") and hasattr(obj, "_vec"):
        obj = obj._vec
    if not hasattr(obj, "_renderer"):
        raise TypeError(f"{type(env).__name__}: not an nsb_gym env")
    if obj.render_mode is None:
        raise ValueError("set_render_options: the env has render_mode=None")
    if obj._renderer is None:
        obj.render()
    r = obj._renderer
    if overlay is not None:
        r.overlay = bool(overlay)
    if trail_seconds is not None:
        r.trail_seconds = float(trail_seconds)
    return r


def _pygame():
    try:
        import pygame
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError("rendering needs pygame: pip install 'nsb-gym[render]'") from exc
    return pygame


class Renderer:
    """Draw environment b of a :class:`~nsb_gym.envs.core.sim.Sim` with pygame.

    Args:
        arena: (xmin, ymin, xmax, ymax) m.
        human: open a window and show frames at ``fps``.
        size: frame width in pixels (height follows the arena's aspect ratio).
        overlay: draw the simulated time and the task errors (default: ``Renderer.overlay``).
        trail_seconds: length of the robots' trails in simulated seconds, 0 for none (default:
            ``Renderer.trail_seconds``; None: ``trail_periods`` control periods).
    """

    #: default of ``overlay``: the text panel with the time and the task errors
    overlay = True
    #: with the overlay, a legend bottom right of what the frame draws
    legend = True
    #: default of ``trail_seconds`` (None: ``trail_periods`` control periods of the env)
    trail_seconds = None
    #: the trails' length in control periods when ``trail_seconds`` is None
    trail_periods = 50
    #: the most samples a trail keeps
    trail_samples = 300

    def __init__(self, arena, human=False, fps=10, size=480, north_up=False, overlay=None,
                 trail_seconds=None):
        pg = _pygame()
        if overlay is not None:
            self.overlay = bool(overlay)
        if trail_seconds is not None:
            self.trail_seconds = float(trail_seconds)
        self._trails = {}  # env index -> [(time, slots (k,), positions (k, 2))]
        self.pg = pg
        self.arena = tuple(map(float, arena))
        #: NED frames (the vessels): x (North) drawn up, y (East) to the right
        self.north_up = bool(north_up)
        if self.north_up:
            x0, y0, x1, y1 = self.arena
            self.arena = (y0, x0, y1, x1)
        w = self.arena[2] - self.arena[0]
        h = self.arena[3] - self.arena[1]
        self.scale = size / w
        self.size = (int(size), int(round(h * self.scale)))
        self.human = human
        self.fps = fps
        if human:
            pg.display.init()
            self.screen = pg.display.set_mode(self.size)
            self.clock = pg.time.Clock()
        self.surface = pg.Surface(self.size)

    def _px(self, p):
        if self.north_up:
            p = (p[1], p[0])
        x = (p[0] - self.arena[0]) * self.scale
        y = (self.arena[3] - p[1]) * self.scale
        return int(round(x)), int(round(y))

    def _pxs(self, q):
        """``_px`` of an (..., 2) array of points: (..., 2) int pixels."""
        q = np.asarray(q, float)
        if self.north_up:
            q = q[..., ::-1]
        x = (q[..., 0] - self.arena[0]) * self.scale
        y = (self.arena[3] - q[..., 1]) * self.scale
        return np.rint(np.stack([x, y], axis=-1)).astype(int)

    def _r(self, r):
        return max(1, int(round(r * self.scale)))

    def draw(self, sim, scenario, b: int = 0):
        """Render environment ``b`` of a :class:`~nsb_gym.envs.core.sim.Sim` through
        the scenario's declared hooks (``layout``, ``draw_extras``, ``safety_radius``)."""
        lay, snap = sim.layout, sim.true_snap
        a = snap.alive[b]
        ball = None if snap.ball is None else snap.ball[b]
        extras = dict(scenario.draw_extras(b))
        extras.update(scenario.draw_state(sim, b))
        m = sim.metrics
        errors = {} if m is None else {k: float(v[b]) for k, v in m.errors.items()}
        return self._frame(lay.points, lay.point_radius, lay.segments, lay.segment_radius,
                           extras, ball, lay.ball or 0.0, snap.positions[b][a],
                           snap.headings[b][a], scenario.safety_radius, sim.cfg.robot_radius,
                           key=int(b), time=float(sim.time[b]), slots=np.flatnonzero(a),
                           errors=errors,
                           zone=_obstacle_zone(scenario, b, ball), dt=sim.cfg.dt)

    def _hull(self, q, t, length, beam):
        """A hull outline (a pointed pentagon, ``length`` x ``beam`` m) at ``q`` heading ``t``."""
        c, s_ = np.cos(t), np.sin(t)
        local = np.array([[0.5 * length, 0.0], [0.2 * length, 0.5 * beam],
                          [-0.5 * length, 0.5 * beam], [-0.5 * length, -0.5 * beam],
                          [0.2 * length, -0.5 * beam]])
        pts = q + local @ np.array([[c, s_], [-s_, c]])
        self.pg.draw.polygon(self.surface, _ROBOT, [self._px(v) for v in pts])
        self.pg.draw.polygon(self.surface, _BARY, [self._px(v) for v in pts], 1)

    def _update_trail(self, key, t, slots, p, window):
        """Add the positions of time ``t`` to trail ``key`` (kept ``window`` s); returns its
        samples."""
        hist = self._trails.setdefault(key, [])
        if hist and t <= hist[-1][0]:
            if t < hist[-1][0]:  # the time went back: a new episode
                hist.clear()
            else:  # the same instant drawn again
                hist.pop()
        hist.append((t, np.asarray(slots).copy(), np.array(p, float, copy=True)))
        cut = t - window - 1e-9
        drop = next((i for i, h in enumerate(hist) if h[0] >= cut), len(hist))
        drop = max(drop, len(hist) - int(self.trail_samples))
        del hist[:drop]
        return hist

    def _draw_trails(self, hist):
        """One polyline per robot slot through its positions in ``hist`` (gaps where it was not
        in the arena)."""
        if len(hist) < 2:
            return
        n = 1 + max((int(h[1].max()) for h in hist if h[1].size), default=-1)
        track = np.full((len(hist), n, 2), np.nan)
        for k, (_, sl, q) in enumerate(hist):
            track[k, sl] = q
        ok = np.isfinite(track[..., 0])
        px = self._pxs(np.where(ok[..., None], track, 0.0))
        for i in range(n):
            run = []
            for k in range(len(hist)):
                if ok[k, i]:
                    run.append(tuple(px[k, i]))
                    continue
                if len(run) > 1:
                    self.pg.draw.lines(self.surface, _TRAIL, False, run, 1)
                run = []
            if len(run) > 1:
                self.pg.draw.lines(self.surface, _TRAIL, False, run, 1)

    def _draw_zone(self, zone):
        """The obstacle safety zones: circles of radius d around the points, the outlines of the
        set within d of each segment."""
        d, pts, segs = zone
        pg, s, r = self.pg, self.surface, self._r(d)
        for q in pts:
            pg.draw.circle(s, _SAFE_OBST, self._px(q), r, 1)
        for a, b in segs:
            u = b - a
            length = float(np.hypot(*u))
            if length == 0.0:
                pg.draw.circle(s, _SAFE_OBST, self._px(a), r, 1)
                continue
            phi = np.arctan2(u[0], -u[1])  # the angle of the left normal (-u_y, u_x)
            ang = np.concatenate([phi - _HALF_TURN, phi - np.pi - _HALF_TURN])
            ring = d * np.stack([np.cos(ang), np.sin(ang)], axis=1)
            ring[:_HALF_TURN.size] += b
            ring[_HALF_TURN.size:] += a
            pg.draw.polygon(s, _SAFE_OBST, [tuple(v) for v in self._pxs(ring)], 1)

    def _text_panel(self, lines):
        """The lines of text top left, on a light translucent panel."""
        pg, s = self.pg, self.surface
        if not pg.font.get_init():
            pg.font.init()
        font = getattr(self, "_font", None) or pg.font.Font(None, 18)
        self._font = font
        rows = [font.render(str(x), True, _BARY) for x in lines]
        w = max(r.get_width() for r in rows) + 8
        h = sum(r.get_height() for r in rows) + 6
        panel = pg.Surface((w, h))
        panel.fill(_PANEL)
        panel.set_alpha(190)
        s.blit(panel, (2, 2))
        y = 5
        for r in rows:
            s.blit(r, (6, y))
            y += r.get_height()

    def _legend(self, rows):
        """The key bottom right: one glyph and label per kind of thing the frame drew, on the
        overlay's translucent panel."""
        if not rows:
            return
        pg, s = self.pg, self.surface
        font = getattr(self, "_small", None) or pg.font.Font(None, 16)
        self._small = font
        labels = [font.render(str(t), True, _BARY) for _, _, t in rows]
        line = max(14, max(lb.get_height() for lb in labels) + 2)
        # columns of at most a third of the frame's height (a wide, low arena: several)
        per = max(3, int(self.size[1] / 3 // line))
        cols = [list(range(k, min(k + per, len(rows)))) for k in range(0, len(rows), per)]
        widths = [30 + max(labels[i].get_width() for i in c) for c in cols]
        w, h = sum(widths), line * len(cols[0]) + 6
        x0, y0 = self.size[0] - w - 4, self.size[1] - h - 4
        panel = pg.Surface((w, h))
        panel.fill(_PANEL)
        panel.set_alpha(200)
        s.blit(panel, (x0, y0))
        at = {i: (x0 + sum(widths[:c]), k) for c, col in enumerate(cols) for k, i in enumerate(col)}
        for i, ((glyph, colour, _), lb) in enumerate(zip(rows, labels)):
            cx, cy = at[i][0] + 13, y0 + 3 + at[i][1] * line + line // 2
            if glyph in ("disc", "robot", "dot"):
                pg.draw.circle(s, colour, (cx, cy), 3 if glyph == "dot" else 5)
                if glyph == "robot":
                    pg.draw.line(s, _BARY, (cx, cy), (cx + 5, cy), 2)
            elif glyph == "ring":
                pg.draw.circle(s, colour, (cx, cy), 6, 1)
            elif glyph in ("line", "arrow", "bar"):
                pg.draw.line(s, colour, (cx - 8, cy), (cx + 8, cy), 4 if glyph == "bar" else 2)
                if glyph == "arrow":
                    pg.draw.circle(s, colour, (cx + 8, cy), 3)
            elif glyph == "cross":
                pg.draw.line(s, colour, (cx - 5, cy - 5), (cx + 5, cy + 5), 2)
                pg.draw.line(s, colour, (cx - 5, cy + 5), (cx + 5, cy - 5), 2)
            elif glyph == "triangle":
                pg.draw.polygon(s, colour, [(cx, cy - 6), (cx - 5, cy + 4), (cx + 5, cy + 4)])
            elif glyph == "hull":
                pts = [(cx + 8, cy), (cx + 3, cy - 4), (cx - 8, cy - 4), (cx - 8, cy + 4),
                       (cx + 3, cy + 4)]
                pg.draw.polygon(s, colour, pts)
                pg.draw.polygon(s, _BARY, pts, 1)
            s.blit(lb, (cx + 13, cy - lb.get_height() // 2))

    def _scale_bar(self):
        """A scale bar bottom left: the round length (1, 2 or 5 x 10^k m) nearest a fifth of the
        arena's width, with its label."""
        pg, s = self.pg, self.surface
        width = self.arena[2] - self.arena[0]
        target = width / 5.0
        k = np.floor(np.log10(target))
        length = min((m * 10.0 ** k for m in (1, 2, 5, 10)), key=lambda v: abs(v - target))
        px = max(1, int(round(length * self.scale)))
        x0, y0 = 10, self.size[1] - 12
        pg.draw.line(s, _BARY, (x0, y0), (x0 + px, y0), 2)
        for x in (x0, x0 + px):
            pg.draw.line(s, _BARY, (x, y0 - 4), (x, y0 + 4), 2)
        label = f"{length:g} m"
        s.blit(self._font.render(label, True, _BARY), (x0 + px + 6, y0 - 7))

    def _frame(self, points, point_radius, segments, segment_radius, extras, ball, ball_radius,
               p, th, safe, rr, key=0, time=None, slots=None, errors=None, zone=None, dt=0.1):
        pg, s = self.pg, self.surface
        s.fill(_BG)
        pg.draw.rect(s, _WALL, pg.Rect(0, 0, *self.size), 2)
        names = dict(_LEGEND_NAMES, **extras.get("legend", {}))
        key_rows: list = []  # the legend: (glyph, colour, label) of what this frame draws

        def shown(glyph, colour, what):
            if names.get(what):
                key_rows.append((glyph, colour, names[what]))

        for pt in points:
            pg.draw.circle(s, _OBST, self._px(pt), self._r(point_radius))
        for a, b in segments:
            pg.draw.line(s, _OBST, self._px(a), self._px(b), max(2, self._r(2 * segment_radius)))
        if len(points) or len(segments):
            shown("disc" if len(points) else "bar", _OBST, "obstacle")
        if zone is not None:
            self._draw_zone(zone)
            if len(zone[1]) or len(zone[2]):
                shown("ring", _SAFE_OBST, "zone")
        window = self.trail_periods * dt if self.trail_seconds is None else self.trail_seconds
        if time is not None and window > 0:
            sl = np.arange(len(p)) if slots is None else slots
            hist = self._update_trail(key, float(time), sl, p, window)
            self._draw_trails(hist)
            if len(hist) > 1:
                shown("line", _TRAIL, "trail")
        if "slots" in extras:
            for q in extras["slots"]:
                pg.draw.circle(s, _SLOT, self._px(q), self._r(0.015), 1)
            shown("ring", _SLOT, "slots")
        if "circle" in extras:
            c, r = extras["circle"]
            pg.draw.circle(s, _SLOT, self._px(c), self._r(r), 1)
            shown("ring", _SLOT, "circle")
        if ball is not None:
            pg.draw.circle(s, _BALL, self._px(ball), self._r(ball_radius))
            shown("disc", _BALL, "ball")
        for c, r in extras.get("circles", ()):  # e.g. comfort zones: (centre (2,), radius m)
            pg.draw.circle(s, (200, 215, 235), self._px(c), self._r(r), 1)
        if len(extras.get("circles", ())):
            shown("ring", (200, 215, 235), "circles")
        for a, b in extras.get("links", ()):  # e.g. radio links: thin segments
            pg.draw.line(s, (170, 190, 220), self._px(a), self._px(b), 1)
        if len(extras.get("links", ())):
            shown("line", (170, 190, 220), "links")
        if "chain" in extras and len(extras["chain"]) > 1:  # e.g. the virtual chain: a polyline
            pg.draw.lines(s, (30, 60, 160), False, [self._px(q) for q in extras["chain"]], 2)
            shown("line", (30, 60, 160), "chain")
        if "path" in extras and len(extras["path"]) > 1:
            pg.draw.lines(s, _SLOT, False, [self._px(q) for q in extras["path"]], 1)
            shown("line", _SLOT, "path")
        hull = extras.get("hull")
        if len(p):
            shown("hull" if hull is not None else "robot", _ROBOT, "robot")
            if safe:
                shown("ring", (235, 200, 170), "safety")
        for q, t in zip(p, th):
            if safe:
                pg.draw.circle(s, (235, 200, 170), self._px(q), self._r(safe / 2), 1)
            if hull is not None:
                self._hull(q, t, *hull)
                continue
            pg.draw.circle(s, _ROBOT, self._px(q), self._r(rr))
            tip = q + rr * np.array([np.cos(t), np.sin(t)])
            pg.draw.line(s, _BARY, self._px(q), self._px(tip), 2)
        if "arrow" in extras:  # e.g. the current: (origin (2,), vector (2,)) m
            o, v = (np.asarray(x, float) for x in extras["arrow"])
            a0, a1 = self._px(o), self._px(o + v)
            pg.draw.line(s, _TARGET, a0, a1, 2)
            pg.draw.circle(s, _TARGET, a1, 3)
            shown("arrow", _TARGET, "arrow")
        overlay = self.overlay and time is not None
        if "text" in extras and not overlay:  # e.g. a time stamp (with the overlay: in its panel)
            if not pg.font.get_init():
                pg.font.init()
            font = getattr(self, "_font", None) or pg.font.Font(None, 18)
            self._font = font
            s.blit(font.render(str(extras["text"]), True, _BARY), (6, 6))
        targets = list(extras.get("targets", ()))
        if "target" in extras:
            targets.append(extras["target"])
        for tgt in targets:
            tx, ty = self._px(tgt)
            pg.draw.line(s, _TARGET, (tx - 6, ty - 6), (tx + 6, ty + 6), 2)
            pg.draw.line(s, _TARGET, (tx - 6, ty + 6), (tx + 6, ty - 6), 2)
        if targets:
            shown("cross", _TARGET, "target")
        for q in extras.get("marked", ()):  # robots drawn apart (e.g. MANET's robot), blue
            pg.draw.circle(s, (30, 60, 200), self._px(q), max(4, self._r(rr)))
        if len(extras.get("marked", ())):
            shown("disc", (30, 60, 200), "marked")
        if "star" in extras:  # e.g. a base station: a filled triangle
            sx, sy = self._px(extras["star"])
            pg.draw.polygon(s, _BARY, [(sx, sy - 7), (sx - 6, sy + 5), (sx + 6, sy + 5)])
            shown("triangle", _BARY, "star")
        if p.shape[0] and extras.get("barycenter", True):
            pg.draw.circle(s, _BARY, self._px(p.mean(0)), 4)
            shown("dot", _BARY, "barycenter")
        if overlay:  # the time (unless the mission's text has it), its text, the task errors
            text = [str(extras["text"])] if "text" in extras else []
            lines = ([] if text and "t = " in text[0] else [f"t = {time:.1f} s"]) + text
            # rounded to 1e-9 first: round-off noise (1e-16) reads 0 in every env and view
            from .scenario import task_error_unit

            self._text_panel(lines + [f"{k}: {round(v, 9) + 0.0:.3g} {task_error_unit(k)}"
                                      for k, v in (errors or {}).items()])
            self._scale_bar()
            if self.legend:
                self._legend(key_rows)
        if self.human:
            self.screen.blit(s, (0, 0))
            pg.event.pump()
            pg.display.flip()
            self.clock.tick(self.fps)
            return None
        tobytes = getattr(pg.image, "tobytes", None) or pg.image.tostring
        w, h = self.size
        return np.frombuffer(tobytes(s, "RGB"), np.uint8).reshape(h, w, 3).copy()

    def close(self):
        """Close the window (if any)."""
        if self.human:
            self.pg.display.quit()


class FrameWindow:
    """A pygame window that shows (H, W, 3) uint8 frames at ``fps`` (``render_mode="human"`` of an
    env whose frames are drawn elsewhere, e.g. in a worker process)."""

    def __init__(self, fps=10):
        self.pg = _pygame()
        self.fps = fps
        self.screen = None
        self.clock = self.pg.time.Clock()

    def show(self, frame: np.ndarray) -> None:
        """Show one frame (the window takes the first frame's size)."""
        pg = self.pg
        h, w = frame.shape[:2]
        if self.screen is None:
            pg.display.init()
            self.screen = pg.display.set_mode((w, h))
        self.screen.blit(pg.surfarray.make_surface(np.ascontiguousarray(frame.swapaxes(0, 1))),
                         (0, 0))
        pg.event.pump()
        pg.display.flip()
        self.clock.tick(self.fps)

    def close(self) -> None:
        """Close the window."""
        if self.screen is not None:
            self.pg.display.quit()
            self.screen = None
