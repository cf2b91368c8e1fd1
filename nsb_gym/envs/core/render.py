"""Pygame renderer (metres to pixels lives here only); deterministic frames.

Draws the arena, static obstacles, the ball, each robot with its heading and safety circle, the
barycenter and its target, formation slots or the circle, and what a mission's ``draw_extras`` /
``draw_state`` add (paths, arrows, text, hulls, rings, links, a chain, marked robots, a base). ``rgb_array`` frames are (H, W, 3)
uint8; ``human`` opens a window (offscreen with ``SDL_VIDEODRIVER=dummy``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["Renderer"]

_BG, _WALL, _OBST = (250, 250, 247), (60, 60, 60), (40, 90, 200)
_ROBOT, _LOST, _BALL = (220, 120, 30), (170, 170, 170), (190, 210, 40)
_TARGET, _BARY, _SLOT = (210, 30, 30), (20, 20, 20), (120, 160, 120)


def _pygame():
    try:
        import pygame
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError("rendering needs pygame: pip install 'nsb-gym[render]'") from exc
    return pygame


class Renderer:
    """Draw a :class:`~nsb_gym.envs.core.sim.MissionSim` with pygame.

    Args:
        arena: (xmin, ymin, xmax, ymax) m.
        human: open a window and show frames at ``fps``.
        size: frame width in pixels (height follows the arena's aspect ratio).
    """

    def __init__(self, arena, human=False, fps=10, size=480, north_up=False):
        pg = _pygame()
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

    def _r(self, r):
        return max(1, int(round(r * self.scale)))

    def draw(self, sim, scenario):
        """Render one frame of a single-env sim; returns it as an array (rgb) or None (human)."""
        extras = scenario.draw_extras()
        if "circle" in extras and extras["circle"][1] is None and hasattr(scenario, "radius"):
            extras["circle"] = (extras["circle"][0], scenario.radius(int(sim.alive.sum())))
        safe = getattr(getattr(scenario, "obstacle", None), "robot_safe_distance", None)
        ball = sim.ball_position
        return self._frame(sim.points, sim.point_radius, sim.segments, sim.segment_radius, extras,
                           ball, sim.world.ball_radius if ball is not None else 0.0,
                           sim.true_positions, sim.true_headings, safe, sim.cfg.robot_radius)

    def draw_batch(self, sim, scenario, b: int):
        """Render environment ``b`` of a :class:`~nsb_gym.envs.core.batch_sim.BatchSim` through
        the scenario's declared hooks (``layout``, ``draw_extras``, ``safety_radius``)."""
        lay, snap = sim.layout, sim.true_snap
        a = snap.alive[b]
        ball = None if snap.ball is None else snap.ball[b]
        extras = dict(scenario.draw_extras(b))
        extras.update(scenario.draw_state(sim, b))
        return self._frame(lay.points, lay.point_radius, lay.segments, lay.segment_radius,
                           extras, ball, lay.ball or 0.0, snap.positions[b][a],
                           snap.headings[b][a], scenario.safety_radius, sim.cfg.robot_radius)

    def _hull(self, q, t, length, beam):
        """A hull outline (a pointed pentagon, ``length`` x ``beam`` m) at ``q`` heading ``t``."""
        c, s_ = np.cos(t), np.sin(t)
        local = np.array([[0.5 * length, 0.0], [0.2 * length, 0.5 * beam],
                          [-0.5 * length, 0.5 * beam], [-0.5 * length, -0.5 * beam],
                          [0.2 * length, -0.5 * beam]])
        pts = q + local @ np.array([[c, s_], [-s_, c]])
        self.pg.draw.polygon(self.surface, _ROBOT, [self._px(v) for v in pts])
        self.pg.draw.polygon(self.surface, _BARY, [self._px(v) for v in pts], 1)

    def _frame(self, points, point_radius, segments, segment_radius, extras, ball, ball_radius,
               p, th, safe, rr):
        pg, s = self.pg, self.surface
        s.fill(_BG)
        pg.draw.rect(s, _WALL, pg.Rect(0, 0, *self.size), 2)
        for pt in points:
            pg.draw.circle(s, _OBST, self._px(pt), self._r(point_radius))
        for a, b in segments:
            pg.draw.line(s, _OBST, self._px(a), self._px(b), max(2, self._r(2 * segment_radius)))
        if "slots" in extras:
            for q in extras["slots"]:
                pg.draw.circle(s, _SLOT, self._px(q), self._r(0.015), 1)
        if "circle" in extras:
            c, r = extras["circle"]
            pg.draw.circle(s, _SLOT, self._px(c), self._r(r), 1)
        if ball is not None:
            pg.draw.circle(s, _BALL, self._px(ball), self._r(ball_radius))
        for c, r in extras.get("circles", ()):  # e.g. comfort zones: (centre (2,), radius m)
            pg.draw.circle(s, (200, 215, 235), self._px(c), self._r(r), 1)
        for a, b in extras.get("links", ()):  # e.g. radio links: thin segments
            pg.draw.line(s, (170, 190, 220), self._px(a), self._px(b), 1)
        if "chain" in extras and len(extras["chain"]) > 1:  # e.g. the virtual chain: a polyline
            pg.draw.lines(s, (30, 60, 160), False, [self._px(q) for q in extras["chain"]], 2)
        if "path" in extras and len(extras["path"]) > 1:
            pg.draw.lines(s, _SLOT, False, [self._px(q) for q in extras["path"]], 1)
        hull = extras.get("hull")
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
        if "text" in extras:  # e.g. a time stamp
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
        for q in extras.get("marked", ()):  # robots drawn apart (e.g. MANET's robot), blue
            pg.draw.circle(s, (30, 60, 200), self._px(q), max(4, self._r(rr)))
        if "star" in extras:  # e.g. a base station: a filled triangle
            sx, sy = self._px(extras["star"])
            pg.draw.polygon(s, _BARY, [(sx, sy - 7), (sx - 6, sy + 5), (sx + 6, sy + 5)])
        if p.shape[0] and extras.get("barycenter", True):
            pg.draw.circle(s, _BARY, self._px(p.mean(0)), 4)
        if self.human:
            self.screen.blit(s, (0, 0))
            pg.event.pump()
            pg.display.flip()
            self.clock.tick(self.fps)
            return None
        return np.transpose(pg.surfarray.array3d(s), (1, 0, 2)).copy()

    def close(self):
        """Close the window (if any)."""
        if self.human:
            self.pg.display.quit()
