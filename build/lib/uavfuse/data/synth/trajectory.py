"""Target motion of one sequence: size track, yaw, and a world path that realises planned events.

The path is a list of waypoints ``(frame, u, v)`` joined per coordinate by SciPy's PCHIP (monotone
cubic Hermite) interpolant and sampled at integer frames. Two properties make the plan exact:

- the path passes through every waypoint, and between two consecutive waypoints each coordinate stays
  between its two values, so the path never leaves the bounding box of two consecutive waypoints;
- PCHIP's slope at a knot lies between its neighbouring segment slopes and the cubic's derivative is
  at most 3x its segment slope, so with every segment slower than ``cap = fm_speed / 3`` (per frame,
  in units of the image diagonal, in every camera) no frame moves as fast as the FM threshold.

Because the sprite is centrally symmetric (``sprite``), the target is visible (``exist = 1``) when its
centre is at least ``D_PX`` pixels on the visible side of a straight edge (image border, roof line,
cloud base) and hidden when that far on the other side, provided the sprite is fully inside along
the edge. Events are therefore planned as edge crossings between two consecutive frames:

- **OV** (out of one camera's view): from the free region, out through one edge of camera ``m`` into
  a strip that camera ``m`` does not see but the other camera does, and back through the same edge;
  absent in ``m`` exactly on ``[start, stop)``, present in the other camera throughout.
- **OC** (occlusion, both cameras): down behind the roof of a tower (a building taller than the
  skyline, in a band reserved at the bottom of the free region) or up into the flat base of a cloud
  bank (a band reserved at the top), and back; absent in both cameras exactly on ``[start, stop)``.
- **FM** bursts: one waypoint segment faster than ``fm_speed`` in every camera.

A sequence carries at most one absence event (OV or OC) plus any FM bursts; everywhere else the target
wanders in the free region ``R_normal`` (fully inside both cameras, above the horizon, outside the
reserved band) by a random walk of waypoints ``motion.waypoint_gap`` frames apart at cruise speed.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PchipInterpolator

from uavfuse.data.synth.config import SynthConfig
from uavfuse.data.synth.geometry import Camera, Rect, sample_rig
from uavfuse.data.synth.sprite import DroneShape, half_extents
from uavfuse.errors import ConfigError

D_PX = 0.75
"""Minimum distance (px, in every camera involved) of the sprite centre from an edge it crosses."""
MARGIN_PX = 1.0
"""Extra margin (px of the camera with the smallest focal length) around 'fully inside'."""
_TRIES = 24


@dataclass(frozen=True)
class Event:
    """A planned event on frames ``[start, stop)``.

    ``kind``: ``"ov"`` (absent in camera ``modality`` only), ``"oc"`` (absent in both, behind
    ``occluders[occluder]``) or ``"fm"`` (a fast-motion burst; frames ``start .. stop`` are its ends).
    """

    kind: str
    start: int
    stop: int
    modality: str | None = None
    occluder: int | None = None


@dataclass(frozen=True)
class Occluder:
    """A world occluder in front of the target, opaque over ``u_lo .. u_hi``.

    ``tower``: a building from the ground up to its roof at ``edge_v``; ``cloud``: a cloud bank whose
    flat base is at ``edge_v`` and which extends upwards beyond the view; its opacity falls off
    linearly over ``fade`` world units beyond ``u_lo`` / ``u_hi`` (0 for a tower).
    """

    kind: str
    u_lo: float
    u_hi: float
    edge_v: float
    fade: float = 0.0


@dataclass(frozen=True)
class Trajectory:
    """World motion of the target over ``T`` frames.

    ``center``: float64[T, 2] world (u, v); ``span``: float64[T] rotor-tip span in world units;
    ``yaw``: float64[T] radians; ``waypoint_frames``: int64[K] frames the path was pinned at.
    """

    center: np.ndarray
    span: np.ndarray
    yaw: np.ndarray
    shape: DroneShape
    events: tuple[Event, ...]
    occluders: tuple[Occluder, ...]
    waypoint_frames: np.ndarray


@dataclass(frozen=True)
class EventRequest:
    """What the sequence asks the planner for (drawn by ``sequence`` from the config)."""

    absence: str | None  # None, "ov" or "oc"
    length: int  # frames of the absence
    ov_modality: str  # camera an OV event leaves
    oc_kind: str  # "tower" or "cloud"
    bursts: tuple[tuple[int, float], ...]  # (frames, speed in units of fm_speed) per FM burst


def speed_limits(cfg: SynthConfig, cams: dict[str, Camera]) -> tuple[float, float]:
    """(cap, fm_unit) in world units per frame: the non-FM segment cap (every camera below the FM
    threshold with 5 % slack) and the speed that reaches ``fm_speed`` in every camera."""
    per_cam = [cfg.attributes.fm_speed * cam.diag / cam.f for cam in cams.values()]
    return 0.95 * min(per_cam) / 3.0, max(per_cam)


def _pchip(times: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    if times.size == 1:
        return np.repeat(values[:1], n, axis=0)
    return PchipInterpolator(times, values, axis=0)(np.arange(n, dtype=np.float64))


def size_track(cfg: SynthConfig, cams: dict[str, Camera], n: int, sv: bool, lr: bool, rng) -> np.ndarray:
    """Span per frame (world units): log-uniform base size, LR shrink, approach/recede ramp for SV,
    a gentle wobble otherwise; scaled up as a whole where a camera would render it below the floor."""
    t_cfg, m_cfg, a_cfg = cfg.target, cfg.motion, cfg.attributes
    base = math.exp(rng.uniform(math.log(t_cfg.size_px[0]), math.log(t_cfg.size_px[1]))) / cams["visible"].f
    base *= a_cfg.lr_factor if lr else 1.0
    log_sv = math.log(a_cfg.sv_ratio)
    ramp = log_sv * rng.uniform(*m_cfg.sv_span) * (1.0 if rng.random() < 0.5 else -1.0)
    mid_frac, mid_jitter = rng.uniform(0.3, 0.7), rng.uniform(-0.2, 0.2)
    knots = max(2, n // 20 + 1)
    wobble = rng.uniform(-0.5, 0.5, size=knots) * m_cfg.scale_wobble * log_sv
    if sv:  # monotone ramp over the sequence: the extremes are the first and last frames
        times = np.array([0.0, mid_frac * (n - 1), n - 1.0])
        logs = np.array([-0.5, mid_frac - 0.5 + mid_jitter * min(mid_frac, 1 - mid_frac), 0.5]) * ramp
    else:
        times, logs = np.linspace(0.0, n - 1.0, knots), wobble
    keep = np.concatenate([[True], np.diff(times) > 0])
    span = base * np.exp(_pchip(times[keep], logs[keep], n))
    smallest_px = min(float(span.min()) * cam.f for cam in cams.values())
    return span * max(1.0, t_cfg.min_size_px / smallest_px)


def yaw_track(cfg: SynthConfig, n: int, rng) -> np.ndarray:
    """Yaw per frame (radians): a random walk of waypoints every 20 frames."""
    knots = max(2, n // 20 + 1)
    steps = np.radians(rng.uniform(-cfg.target.yaw_step_deg, cfg.target.yaw_step_deg, size=knots))
    steps[0] = rng.uniform(0.0, 2 * math.pi)
    return _pchip(np.linspace(0.0, n - 1.0, knots), np.cumsum(steps), n)


class _Planner:
    """Builds the waypoint list of one sequence; see the module docstring."""

    def __init__(self, cfg: SynthConfig, cams: dict[str, Camera], span: np.ndarray, shape, rng):
        self.cfg, self.cams, self.rng = cfg, cams, rng
        self.cap, self.fm_unit = speed_limits(cfg, cams)
        self.cruise = self.cap * rng.uniform(*cfg.motion.cruise)
        f_min = min(cam.f for cam in cams.values())
        self.margin = MARGIN_PX / f_min
        self.d = {name: D_PX / cam.f for name, cam in cams.items()}
        self.d_both = max(self.d.values())
        extents = [
            np.array(half_extents(float(span.max()) * cam.f, shape.squash)) / cam.f for cam in cams.values()
        ]
        self.hu, self.hv = (float(v) for v in np.max(extents, axis=0))  # world units, both cameras
        common = Rect(-math.inf, math.inf, self.hv + self.margin, math.inf)  # centre above the horizon
        for cam in cams.values():
            common = common.intersect(cam.rect.shrink(self.hu + self.margin, self.hv + self.margin))
        if common.empty:
            vis, ir = cams["visible"], cams["infrared"]
            raise ConfigError(
                f"synth: a target of span {span.max() * vis.f:.1f} visible px fits nowhere inside both "
                f"fields of view above the horizon (visible {vis.width}x{vis.height}, infrared "
                f"{ir.width}x{ir.height}); reduce synth.target.size_px or adjust the camera offsets/fov"
            )
        self.common = common
        self.normal = common

    # -- sampling helpers -------------------------------------------------------------------------
    def _uniform(self, rect: Rect) -> np.ndarray:
        return np.array([self.rng.uniform(rect.u_lo, rect.u_hi), self.rng.uniform(rect.v_lo, rect.v_hi)])

    def _in_disk(self, rect: Rect, centre: np.ndarray, radius: float) -> np.ndarray:
        """A uniform point of ``rect`` within ``radius`` of ``centre`` (``centre`` itself if none found)."""
        box = rect.intersect(
            Rect(centre[0] - radius, centre[0] + radius, centre[1] - radius, centre[1] + radius)
        )
        if not box.empty:
            for _ in range(_TRIES):
                p = self._uniform(box)
                if np.hypot(*(p - centre)) <= radius:
                    return p
        return rect.clip(centre)

    def _bridge(self, rect: Rect, t0: int, p0: np.ndarray, t1: int, p1: np.ndarray) -> list:
        """Waypoints strictly between ``(t0, p0)`` and ``(t1, p1)`` inside ``rect`` (convex), each hop
        slower than ``max(cruise, |p1 - p0| / (t1 - t0))`` and still able to reach ``p1`` in time."""
        speed = max(self.cruise, float(np.hypot(*(p1 - p0))) / max(t1 - t0, 1))
        out, t, p = [], t0, p0
        while True:
            t_next = t + int(
                self.rng.integers(self.cfg.motion.waypoint_gap[0], self.cfg.motion.waypoint_gap[1] + 1)
            )
            if t_next >= t1 - self.cfg.motion.waypoint_gap[0] // 2:
                return out
            for _ in range(_TRIES):
                q = self._in_disk(rect, p, speed * (t_next - t))
                if np.hypot(*(q - p1)) <= speed * (t1 - t_next):
                    break
            else:
                q = p + (p1 - p) * (t_next - t) / (t1 - t)
            out.append((t_next, q))
            t, p = t_next, q

    # -- free walk with FM bursts -------------------------------------------------------------------
    def walk(self, t_from: int, p: np.ndarray, t_to: int, bursts: list[tuple[int, int, float]]) -> list:
        """Random walk in ``normal`` from ``(t_from, p)`` to frame ``t_to`` (either direction in time),
        through the bursts ``(start, frames, speed)`` lying between; returns new waypoints and the
        bursts realised. The anchor itself is not returned."""
        step = 1 if t_to >= t_from else -1
        gap_lo, gap_hi = self.cfg.motion.waypoint_gap
        forced = {}
        for start, frames, speed in bursts:  # a burst is entered at its first end in walking order
            enter, leave = (start, start + frames) if step > 0 else (start + frames, start)
            forced[enter] = (leave, speed * self.fm_unit * frames)
        out, realised, t = [], [], t_from
        while t != t_to:
            if t in forced:
                leave, dist = forced[t]
                q = self._burst_end(p, dist)
                if q is not None:
                    out.append((leave, q))
                    realised.append((min(t, leave), abs(leave - t)))
                    t, p = leave, q
                    continue
            t_next = t + step * int(self.rng.integers(gap_lo, gap_hi + 1))
            pending = [b for b in forced if (b - t) * step > 0]
            limit = min(pending, key=lambda b: abs(b - t)) if pending else t_to
            if (t_next - limit) * step > 0 or abs(limit - t_next) < gap_lo // 2:
                t_next = limit
            p = self._in_disk(self.normal, p, self.cruise * abs(t_next - t))
            out.append((t_next, p))
            t = t_next
        return out, realised

    def _burst_end(self, p: np.ndarray, dist: float) -> np.ndarray | None:
        for _ in range(_TRIES):
            angle = self.rng.uniform(0.0, 2 * math.pi)
            q = p + dist * np.array([math.cos(angle), math.sin(angle)])
            if self.normal.contains(q):
                return q
        return None

    # -- absence events -----------------------------------------------------------------------------
    def ov_sides(self, m: str) -> list[tuple[str, Rect]]:
        """Feasible exits from camera ``m``: (side, strip of centres outside ``m``, seen by the other)."""
        other = "infrared" if m == "visible" else "visible"
        rm, ro = self.cams[m].rect, self.cams[other].rect
        dm, do = self.d[m], self.d[other]
        n = self.normal
        strips = {
            "top": Rect(n.u_lo, n.u_hi, rm.v_hi + dm, ro.v_hi - do),
            "bottom": Rect(n.u_lo, n.u_hi, max(ro.v_lo + do, self.hv + self.margin), rm.v_lo - dm),
            "left": Rect(ro.u_lo + do, rm.u_lo - dm, n.v_lo, n.v_hi),
            "right": Rect(rm.u_hi + dm, ro.u_hi - do, n.v_lo, n.v_hi),
        }
        return [(side, strip) for side, strip in strips.items() if not strip.empty]

    def plan_ov(self, m: str, length: int, side: str, strip: Rect) -> tuple[list, int, int]:
        """Waypoints of an OV excursion, frames relative to its first waypoint (in the free region);
        returns (points, duration, first absent frame)."""
        rm, n, dm = self.cams[m].rect, self.normal, self.d[m]
        axis = 1 if side in ("top", "bottom") else 0
        sign = 1.0 if side in ("top", "right") else -1.0
        edge = {"top": rm.v_hi, "bottom": rm.v_lo, "left": rm.u_lo, "right": rm.u_hi}[side]
        boundary = {"top": n.v_hi, "bottom": n.v_lo, "left": n.u_lo, "right": n.u_hi}[side]
        along = (n.u_lo, n.u_hi) if axis == 1 else (n.v_lo, n.v_hi)
        depth = abs(edge - sign * dm - boundary)  # zone between the free region and the edge
        k = max(1, math.ceil(depth / self.cruise))
        slack = max(0.0, (self.cruise - 2 * dm) / 2)
        strip_depth = (strip.v_hi - strip.v_lo) if axis == 1 else (strip.u_hi - strip.u_lo)

        def point(a: float, q: float) -> np.ndarray:
            return np.array([a, q]) if axis == 0 else np.array([q, a])

        q_in = self.rng.uniform(*along)
        reach = self.cruise * max(length - 1, 0)
        q_out = self.rng.uniform(max(along[0], q_in - reach / 2), min(along[1], q_in + reach / 2))
        a_in, a_out = (edge - sign * (dm + self.rng.uniform(0, slack)) for _ in range(2))
        b_in, b_out = (edge + sign * (dm + self.rng.uniform(0, min(slack, strip_depth))) for _ in range(2))
        s = k + 1  # first absent frame, relative to A_in
        pts = [(0, point(boundary, q_in)), (k, point(a_in, q_in)), (s, point(b_in, q_in))]
        if length > 1:
            p_last = point(b_out, q_out)
            pts += self._bridge(strip, s, pts[-1][1], s + length - 1, p_last)
            pts.append((s + length - 1, p_last))
        else:
            q_out = q_in
        e = s + length
        pts += [(e, point(a_out, q_out)), (e + k, point(boundary, q_out))]
        return pts, e + k, s

    def reserve_band(self, kind: str) -> Rect | None:
        """Reserve the occluder band (bottom for a tower, top for a cloud); returns the event region
        before placing the occluder horizontally, or None if the free region is too small."""
        c = self.common
        band = max(self.cfg.motion.band_frac * c.height, 2 * self.d_both + self.margin)
        if band > 0.8 * c.height:
            return None
        if kind == "tower":
            self.normal = c.replace(v_lo=c.v_lo + band)
            self.edge_v = self.normal.v_lo - self.d_both
            return c.replace(v_hi=self.edge_v - self.d_both)
        self.normal = c.replace(v_hi=c.v_hi - band)
        self.edge_v = self.normal.v_hi + self.d_both
        return c.replace(v_lo=self.edge_v + self.d_both)

    def plan_oc(self, kind: str, length: int, region: Rect) -> tuple[list, int, Occluder]:
        """Waypoints of a dip behind a tower roof / climb into a cloud base (frames relative to the
        first waypoint; the first hidden frame is 1). The occluder is as wide as a building
        (``scene.building_width``) or a cloud (``scene.cloud_width``), at least wide enough to hide the
        sprite over the horizontal room it drifts in while hidden."""
        sign = -1.0 if kind == "tower" else 1.0  # direction of the hidden side
        d, edge = self.d_both, self.edge_v
        room = min(self.rng.uniform(1.0, 2.0) * max(self.cruise * max(length - 1, 1), 2 * d), region.width)
        centre = self.rng.uniform(region.u_lo + room / 2, region.u_hi - room / 2)
        needed = room + 2 * (self.hu + self.margin)  # the sprite is fully behind it horizontally
        widths = self.cfg.scene.building_width if kind == "tower" else self.cfg.scene.cloud_width
        vis = self.cams["visible"]
        extra = max(0.0, self.rng.uniform(*widths) * vis.width / vis.f - needed)
        shift = self.rng.uniform(0.0, extra)
        if kind == "tower":
            u_lo = centre - needed / 2 - shift
            occluder = Occluder(kind, u_lo, u_lo + needed + extra, edge)
        else:  # soft flanks of the extra width around the opaque core
            occluder = Occluder(
                kind, centre - needed / 2, centre + needed / 2, edge, fade=0.5 * extra + self.hu
            )
        hidden = region.replace(u_lo=centre - room / 2, u_hi=centre + room / 2)
        slack = max(0.0, (self.cruise - 2 * d) / 2)
        depth = hidden.height
        q_in = self.rng.uniform(hidden.u_lo, hidden.u_hi)
        reach = self.cruise * max(length - 1, 0)
        q_out = self.rng.uniform(max(hidden.u_lo, q_in - reach / 2), min(hidden.u_hi, q_in + reach / 2))
        v_in, v_out = (edge - sign * (d + self.rng.uniform(0, slack)) for _ in range(2))
        w_in, w_out = (edge + sign * (d + self.rng.uniform(0, min(slack, depth))) for _ in range(2))
        pts = [(0, np.array([q_in, v_in])), (1, np.array([q_in, w_in]))]
        if length > 1:
            p_last = np.array([q_out, w_out])
            pts += self._bridge(hidden, 1, pts[-1][1], length, p_last)
            pts.append((length, p_last))
        else:
            q_out = q_in
        pts.append((length + 1, np.array([q_out, v_out])))
        return pts, length + 1, occluder


def plan_trajectory(
    cfg: SynthConfig, cams: dict[str, Camera], n: int, request: EventRequest, sv: bool, lr: bool, rng
) -> Trajectory:
    """Plan the target's motion over ``n`` frames for ``request``; events that do not fit are dropped
    (the returned ``events`` list what was realised)."""
    shape = DroneShape(6 if rng.random() < cfg.target.hexa_share else 4, rng.uniform(*cfg.target.squash))
    span = size_track(cfg, cams, n, sv, lr, rng)
    yaw = yaw_track(cfg, n, rng)
    planner = _Planner(cfg, cams, span, shape, rng)
    group, duration, event, occluders = None, 0, None, ()
    length = min(request.length, n - 4)
    if request.absence == "ov" and length >= 1:
        sides = planner.ov_sides(request.ov_modality)
        preferred = [s for s in sides if s[0] != "bottom"] or sides
        if preferred:
            side, strip = preferred[int(rng.integers(len(preferred)))]
            group, duration, start = planner.plan_ov(request.ov_modality, length, side, strip)
            event = Event("ov", start, start + length, modality=request.ov_modality)
    elif request.absence == "oc" and length >= 1:
        region = planner.reserve_band(request.oc_kind)
        if region is not None and not region.empty:
            group, duration, occluder = planner.plan_oc(request.oc_kind, length, region)
            occluders = (occluder,)
            event = Event("oc", 1, 1 + length, occluder=0)
    if group is not None and duration > n - 3:
        group, event, occluders, planner.normal = None, None, (), planner.common
    bursts = [(frames, speed) for frames, speed in request.bursts]
    if group is None:
        t_g = None
        free = [(0, n - 1)]
    else:
        t_g = int(rng.integers(1, n - 2 - duration + 1))
        free = [(0, t_g), (t_g + duration, n - 1)]
    placed = _place_bursts(bursts, free, rng)
    events: list[Event] = []
    if group is None:
        p0 = planner._uniform(planner.normal)
        walked, realised = planner.walk(0, p0, n - 1, placed)
        points = [(0, p0), *walked]
    else:
        points = [(t_g + t, p) for t, p in group]
        before, realised_a = planner.walk(t_g, points[0][1], 0, [b for b in placed if b[0] < t_g])
        after, realised_b = planner.walk(
            points[-1][0], points[-1][1], n - 1, [b for b in placed if b[0] >= t_g]
        )
        points = before + points + after
        realised = realised_a + realised_b
        events.append(Event(event.kind, event.start + t_g, event.stop + t_g, event.modality, event.occluder))
    events += [Event("fm", start, start + frames) for start, frames in realised]
    points.sort(key=lambda tp: tp[0])
    times = np.array([t for t, _ in points], dtype=np.int64)
    if np.any(np.diff(times) <= 0):
        raise RuntimeError(f"planner bug: waypoint frames not strictly increasing: {times.tolist()}")
    centre = _pchip(times.astype(np.float64), np.stack([p for _, p in points]), n)
    return Trajectory(
        centre, span, yaw, shape, tuple(sorted(events, key=lambda e: e.start)), occluders, times
    )


def _place_bursts(bursts: list[tuple[int, float]], free: list[tuple[int, int]], rng) -> list:
    """Place bursts ``(frames, speed)`` without overlap inside the free intervals ``[a, b]`` (frames);
    a burst that finds no room is dropped. Returns ``(start, frames, speed)`` sorted by start."""
    placed: list[tuple[int, int, float]] = []
    for frames, speed in bursts:
        slots = []
        for a, b in free:
            lo, hi = a + 1, b - 1 - frames  # keep both interval ends free
            taken = [(s, s + f) for s, f, _ in placed if a <= s <= b]
            slots += [
                s for s in range(lo, hi + 1) if all(s + frames + 1 < t0 or s > t1 + 1 for t0, t1 in taken)
            ]
        if slots:
            placed.append((int(slots[int(rng.integers(len(slots)))]), frames, speed))
    return sorted(placed)


def check_nominal_geometry(cfg: SynthConfig) -> None:
    """``ConfigError`` unless the nominal rig (no jitter, mid horizon) leaves room for the largest base
    target inside both views, the speed cap allows an edge crossing between two frames, and each
    camera with a one-modality absence budget has an edge beyond which the other camera still sees the
    target (where its out-of-view events happen)."""
    nominal = copy.deepcopy(cfg)
    for cam in (nominal.visible, nominal.infrared):
        cam.hfov_jitter, cam.offset_jitter_deg = 0.0, 0.0
    mid = sum(cfg.scene.horizon) / 2
    nominal.scene.horizon = [mid, mid]
    rng = np.random.default_rng(0)
    cams = sample_rig(nominal, rng)
    span = np.array([cfg.target.size_px[1] / cams["visible"].f])
    planner = _Planner(nominal, cams, span, DroneShape(4, cfg.target.squash[1]), rng)
    for name, d in planner.d.items():
        if 2 * d >= planner.cap:
            raise ConfigError(
                f"synth.attributes.fm_speed = {cfg.attributes.fm_speed}: the non-FM speed cap is below "
                f"{2 * D_PX} {name} px per frame, too slow to cross an edge between two frames"
            )
    p = cfg.presence
    absent = {"visible": 1.0 - p.visible, "infrared": 1.0 - p.infrared}
    both = p.shared * min(absent.values())
    for modality, other in (("visible", "infrared"), ("infrared", "visible")):
        if absent[modality] - both > 1e-12 and not planner.ov_sides(modality):
            raise ConfigError(
                f"synth.presence.{modality} = {getattr(p, modality)} needs out-of-view events of the "
                f"{modality} camera, but the {other} camera sees nothing beyond any {modality} image edge "
                f"for a {cfg.target.size_px[1]} px target; widen the {other} field of view, offset it "
                f"(synth.{other}.hfov_deg / offset_deg) or lower synth.presence.shared"
            )
