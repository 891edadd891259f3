"""Ego-versus-agent collisions over time with python-fcl: NC with NAVSIM's at-fault rules, and TTC.

Each ego state and each agent state is a tall FCL box (2D test: H = 100 m, all at z = 0).
A compiled (numba) broadphase over all (candidate, step, agent) triples (bounding circles, then the
separating-axis test on the four box axes, padded by `SAT_MARGIN_M`: a conservative test) keeps
the pairs that may touch; FCL's box-box narrowphase decides those, in time order, stopping at the
first collision of each (candidate, agent) for NC and at the first counted hit of each candidate
for TTC. Nothing but the decision for a pair comes from anything other than FCL; the front-bumper
test of the classification is an exact segment-versus-box clip in numpy.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import fcl
import numpy as np
from numba import njit

from hybridplan.scene import wrap_angle
from hybridplan.scoring.agents import AgentTracks
from hybridplan.scoring.config import CollisionConfig, TTCConfig

BOX_HEIGHT_M = 100.0


class CollisionType(IntEnum):
    NONE = 0
    STOPPED_EGO = 1
    STOPPED_TRACK = 2
    REAR = 3
    FRONT = 4
    LATERAL = 5


@dataclass(frozen=True)
class CollisionInputs:
    """What both the FCL checker and the shapely oracle need; arrays for K candidates, T steps, N agents."""

    ego_xyh: np.ndarray            # (K, T, 3) box centre poses
    ego_rear_xy_m: np.ndarray      # (K, T, 2) rear axle: where NAVSIM measures ahead / behind from
    ego_speed_mps: np.ndarray      # (K, T)
    ego_length_m: float
    ego_width_m: float
    lateral_at_fault: np.ndarray   # (K, T) MULTIPLE_LANES | NON_DRIVABLE
    ttc_area: np.ndarray           # (K, T) MULTIPLE_LANES | NON_DRIVABLE | IN_INTERSECTION
    agents: AgentTracks            # (N, T)


@dataclass(frozen=True)
class CollisionResult:
    nc: np.ndarray                 # (K,) 1, 0.5 or 0
    first_step: np.ndarray         # (K, N) step of the first collision with each agent, -1 if none
    kind: np.ndarray               # (K, N) CollisionType of that collision
    at_fault: np.ndarray           # (K, N) bool
    ttc: np.ndarray                # (K,) 1 or 0
    ttc_step: np.ndarray           # (K,) step of the first counted TTC hit, -1 if none
    ignored_agents: np.ndarray     # (N,) bool: overlapping the ego at t0, left out of NC and TTC
    pairs_tested: int = 0          # narrowphase tests run (for profiling)


def _angle_to(ego_xy, ego_heading, agent_xy) -> np.ndarray:
    """Unsigned angle (deg) between the ego heading and the vector from the ego centre to the agent centre."""
    d = agent_xy - ego_xy
    return np.degrees(np.abs(wrap_angle(np.arctan2(d[..., 1], d[..., 0]) - ego_heading)))


def segment_hits_box(p0: np.ndarray, p1: np.ndarray, centre: np.ndarray, heading: np.ndarray, length: np.ndarray,
                     width: np.ndarray) -> np.ndarray:
    """Whether segments p0-p1 (M, 2) meet the closed boxes (M,): a Liang-Barsky clip in each box's frame."""
    c, s = np.cos(heading), np.sin(heading)
    rot = np.stack([np.stack([c, s], axis=-1), np.stack([-s, c], axis=-1)], axis=-2)      # (M, 2, 2)
    a = (rot @ (p0 - centre)[..., None])[..., 0]
    d = (rot @ (p1 - centre)[..., None])[..., 0] - a
    t0, t1 = np.zeros(len(a)), np.ones(len(a))
    hit = np.ones(len(a), dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        for axis, half in ((0, length / 2.0), (1, width / 2.0)):
            for sign in (-1.0, 1.0):
                p = sign * d[:, axis]
                q = half - sign * a[:, axis]
                hit &= (p != 0.0) | (q >= 0)                  # parallel to this edge and outside it
                r = q / p
                t0 = np.where(p < 0, np.maximum(t0, r), t0)
                t1 = np.where(p > 0, np.minimum(t1, r), t1)
    return hit & (t0 <= t1)


def front_bumper(ego_xyh: np.ndarray, length: float, width: float) -> tuple[np.ndarray, np.ndarray]:
    """The ends (..., 2) of the front edges of ego boxes (..., 3)."""
    x, y, h = ego_xyh[..., 0], ego_xyh[..., 1], ego_xyh[..., 2]
    c, s = np.cos(h), np.sin(h)
    f = np.stack([x + c * length / 2, y + s * length / 2], axis=-1)
    n = np.stack([-s, c], axis=-1) * width / 2
    return f + n, f - n


def classify(inp: CollisionInputs, k, t, a, cfg: CollisionConfig) -> np.ndarray:
    """NAVSIM's collision types (`CollisionType` codes) of the first collisions of candidates k with
    agents a at steps t (index arrays, or scalars), in the spec's order.

    As NAVSIM's `get_collision_type`: a stopped track is a static object or an agent whose speed
    at its first recorded step is at most `stopped_agent_speed_mps`; behind is measured from the
    ego's rear axle."""
    k, t, a = (np.asarray(i, dtype=np.int64) for i in (k, t, a))
    shape = k.shape
    k, t, a = k.reshape(-1), t.reshape(-1), a.reshape(-1)
    ag = inp.agents
    kind = np.full(len(k), int(CollisionType.LATERAL))
    kind[ag.initial_speed_mps[a] <= cfg.stopped_agent_speed_mps] = CollisionType.STOPPED_TRACK
    kind[ag.is_static[a]] = CollisionType.STOPPED_TRACK
    kind[inp.ego_speed_mps[k, t] <= cfg.stopped_ego_speed_mps] = CollisionType.STOPPED_EGO
    rest = np.flatnonzero(kind == CollisionType.LATERAL)
    if len(rest):
        k, t, a = k[rest], t[rest], a[rest]
        ego = inp.ego_xyh[k, t]
        behind = _angle_to(inp.ego_rear_xy_m[k, t], ego[:, 2], ag.xy_m[a, t]) > cfg.behind_angle_deg
        p0, p1 = front_bumper(ego, inp.ego_length_m, inp.ego_width_m)
        front = segment_hits_box(p0, p1, ag.xy_m[a, t], ag.heading_rad[a, t], ag.length_m[a], ag.width_m[a])
        kind[rest] = np.where(behind, int(CollisionType.REAR), np.where(front, int(CollisionType.FRONT),
                                                                        int(CollisionType.LATERAL)))
    return kind.reshape(shape)


def is_at_fault(kind: np.ndarray, lateral_at_fault: np.ndarray) -> np.ndarray:
    return (kind == CollisionType.STOPPED_TRACK) | (kind == CollisionType.FRONT) | (
        (kind == CollisionType.LATERAL) & lateral_at_fault)


def collision_penalty(is_static: np.ndarray, cfg: CollisionConfig) -> np.ndarray:
    """NC for an at-fault collision with an agent: road users (vulnerable ones included)
    `at_fault_score`, every other object (unknown types included) `static_object_score`."""
    return np.where(is_static, cfg.static_object_score, cfg.at_fault_score)


def nc_from_first_collisions(inp: CollisionInputs, first_step: np.ndarray, cfg: CollisionConfig):
    """Classify each (candidate, agent) first collision and reduce to NC per candidate."""
    k_n, n = first_step.shape
    kind = np.zeros((k_n, n), dtype=np.int64)
    fault = np.zeros((k_n, n), dtype=bool)
    nc = np.ones(k_n)
    kk, aa = np.nonzero(first_step >= 0)
    if len(kk):
        tt = first_step[kk, aa]
        kind[kk, aa] = classify(inp, kk, tt, aa, cfg)
        fault[kk, aa] = is_at_fault(kind[kk, aa], inp.lateral_at_fault[kk, tt])
        sel = fault[kk, aa]
        np.minimum.at(nc, kk[sel], collision_penalty(inp.agents.is_static[aa[sel]], cfg))
    return nc, kind, fault


def ttc_deltas(cfg: TTCConfig, dt_s: float) -> np.ndarray:
    return np.array([int(round(d / dt_s)) for d in cfg.deltas_s], dtype=np.int64)


def ttc_projections(inp: CollisionInputs, cfg: TTCConfig, dt_s: float) -> np.ndarray:
    """Ego boxes moved ahead at their current speed and heading by each delta: (K, S, D, 3), S = last_step + 1."""
    s = cfg.last_step + 1
    ego = inp.ego_xyh[:, :s]
    shift = inp.ego_speed_mps[:, :s, None] * np.asarray(cfg.deltas_s)  # (K, S, D)
    proj = np.empty(ego.shape[:2] + (len(cfg.deltas_s), 3))
    proj[..., 0] = ego[..., None, 0] + shift * np.cos(ego[..., None, 2])
    proj[..., 1] = ego[..., None, 1] + shift * np.sin(ego[..., None, 2])
    proj[..., 2] = ego[..., None, 2]
    return proj


def ttc_counts(inp: CollisionInputs, k, s, a, agent_step, cfg: TTCConfig, behind_angle_deg: float,
               agents: AgentTracks | None = None) -> np.ndarray:
    """Whether a hit of candidate k's box projected from step s with agent a at `agent_step` counts
    for TTC (index arrays); `a` indexes `agents` (default: all of `inp.agents`). As NAVSIM, the
    angle is measured from the unprojected rear axle at step s to the agent's centre at
    `agent_step`, and the ego areas are those of step s."""
    ag = inp.agents if agents is None else agents
    ang = _angle_to(inp.ego_rear_xy_m[k, s], inp.ego_xyh[k, s, 2], ag.xy_m[a, agent_step])
    counts = (ang < cfg.ahead_angle_deg) | (inp.ttc_area[k, s] & (ang <= behind_angle_deg))
    return counts & (inp.ego_speed_mps[k, s] >= cfg.min_speed_mps) & ag.valid[a, agent_step]


def first_counted_ttc_hits(kk: np.ndarray, ss: np.ndarray, aa: np.ndarray, counted: np.ndarray, hit,
                           k_n: int) -> tuple[np.ndarray, np.ndarray]:
    """TTC (K,) and the step of each candidate's first counted hit, from pairs ordered by candidate,
    step, delta and agent; `hit(i)` decides pair i. As NAVSIM, an agent whose first hit does not
    count is ignored for the rest of that candidate's TTC check."""
    ttc = np.ones(k_n)
    ttc_step = np.full(k_n, -1, dtype=np.int64)
    for i0, i1 in _groups(kk):
        ignored: set[int] = set()
        for i in range(i0, i1):
            a = int(aa[i])
            if a in ignored or not hit(i):
                continue
            if counted[i]:
                ttc[int(kk[i0])] = 0.0
                ttc_step[int(kk[i0])] = ss[i]
                break
            ignored.add(a)
    return ttc, ttc_step


def overlapping_at_t0(inp: CollisionInputs, collide) -> np.ndarray:
    """(N,) agents whose box overlaps the ego box at t = 0 (same for every candidate)."""
    n = len(inp.agents)
    out = np.zeros(n, dtype=bool)
    if not n:
        return out
    ego0 = inp.ego_xyh[0, 0]
    ag = inp.agents
    r = np.hypot(inp.ego_length_m, inp.ego_width_m) / 2 + np.hypot(ag.length_m, ag.width_m) / 2
    near = ag.valid[:, 0] & (np.sum((ag.xy_m[:, 0] - ego0[:2]) ** 2, axis=-1) < r * r)
    for a in np.flatnonzero(near):
        out[a] = collide(ego0, a, 0)
    return out


SAT_MARGIN_M = 1e-6
"""Padding of the numpy separating-axis prefilter: it drops only pairs more than this far apart
along some box axis, which every exact test (FCL, shapely) calls apart too."""


def _groups(sorted_keys: np.ndarray):
    """(start, stop) of each run of equal values in a sorted key array."""
    if not len(sorted_keys):
        return []
    cut = np.flatnonzero(sorted_keys[1:] != sorted_keys[:-1]) + 1
    return zip(np.r_[0, cut].tolist(), np.r_[cut, len(sorted_keys)].tolist())


class _Boxes:
    """Agent boxes of one check, laid out for the broadphase: poses (T, N), half extents, reach²."""

    def __init__(self, inp: CollisionInputs, ag: AgentTracks):
        self.ax_t = np.ascontiguousarray(ag.xy_m[..., 0].T)
        self.ay_t = np.ascontiguousarray(ag.xy_m[..., 1].T)
        self.ah_t = np.ascontiguousarray(ag.heading_rad.T)
        self.valid_t = np.ascontiguousarray(ag.valid.T)
        self.hl, self.hw = float(inp.ego_length_m / 2), float(inp.ego_width_m / 2)
        self.a_hl = np.ascontiguousarray(ag.length_m / 2, dtype=np.float64)
        self.a_hw = np.ascontiguousarray(ag.width_m / 2, dtype=np.float64)
        self.reach2 = (np.hypot(self.hl, self.hw) + np.hypot(self.a_hl, self.a_hw)) ** 2      # (N,)


@njit(cache=True, inline="always")
def _may_touch(ex, ey, eh, ax, ay, ah, hl, hw, ahl, ahw, reach2, margin):
    """Bounding circles, then the separating-axis test on the four box axes padded by `margin`:
    False only for boxes clearly apart."""
    dx, dy = ax - ex, ay - ey
    if dx * dx + dy * dy >= reach2:
        return False
    ec, es, ac, as_ = np.cos(eh), np.sin(eh), np.cos(ah), np.sin(ah)
    cphi = abs(ac * ec + as_ * es)                  # |cos(agent heading - ego heading)|
    sphi = abs(as_ * ec - ac * es)
    return (abs(ec * dx + es * dy) <= hl + ahl * cphi + ahw * sphi + margin
            and abs(ec * dy - es * dx) <= hw + ahl * sphi + ahw * cphi + margin
            and abs(ac * dx + as_ * dy) <= ahl + hl * cphi + hw * sphi + margin
            and abs(ac * dy - as_ * dx) <= ahw + hl * sphi + hw * cphi + margin)


@njit(cache=True)
def _nc_candidate_pairs(ego_xyh, hl, hw, ax_t, ay_t, ah_t, a_hl, a_hw, reach2, valid_t, margin):
    """(k, t, a) of every candidate box and valid agent box that may touch, ordered by k, a, t."""
    k_n, t_n, n = ego_xyh.shape[0], ego_xyh.shape[1], ax_t.shape[1]
    out = []
    for k in range(k_n):
        for a in range(n):
            for t in range(t_n):
                if valid_t[t, a] and _may_touch(ego_xyh[k, t, 0], ego_xyh[k, t, 1], ego_xyh[k, t, 2], ax_t[t, a],
                                                ay_t[t, a], ah_t[t, a], hl, hw, a_hl[a], a_hw[a], reach2[a], margin):
                    out.append((k, t, a))
    arr = np.empty((len(out), 3), dtype=np.int64)
    for i in range(len(out)):
        arr[i, 0], arr[i, 1], arr[i, 2] = out[i]
    return arr[:, 0], arr[:, 1], arr[:, 2]


@njit(cache=True)
def _ttc_candidate_pairs(proj, steps, moving, hl, hw, ax_t, ay_t, ah_t, a_hl, a_hw, reach2, valid_t, margin):
    """(k, s, d, a) of every moving projected box (K, S, D) and valid agent box at step steps[s, d] that may
    touch, ordered by k, s, d, a."""
    k_n, s_n, d_n, n = proj.shape[0], proj.shape[1], proj.shape[2], ax_t.shape[1]
    out = []
    for k in range(k_n):
        for s in range(s_n):
            if not moving[k, s]:
                continue
            for d in range(d_n):
                t = steps[s, d]
                for a in range(n):
                    if valid_t[t, a] and _may_touch(proj[k, s, d, 0], proj[k, s, d, 1], proj[k, s, d, 2], ax_t[t, a],
                                                    ay_t[t, a], ah_t[t, a], hl, hw, a_hl[a], a_hw[a], reach2[a],
                                                    margin):
                        out.append((k, s, d, a))
    arr = np.empty((len(out), 4), dtype=np.int64)
    for i in range(len(out)):
        arr[i, 0], arr[i, 1], arr[i, 2], arr[i, 3] = out[i]
    return arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3]


class FclCollisionChecker:
    """NC and TTC decisions with FCL narrowphase on broadphase-filtered pairs."""

    def __init__(self, collision: CollisionConfig, ttc: TTCConfig, dt_s: float = 0.1):
        self.cfg = collision
        self.ttc_cfg = ttc
        self.dt = dt_s
        self._request = fcl.CollisionRequest()
        self._ego_cache: dict[tuple[float, float], fcl.CollisionObject] = {}

    def _ego_object(self, length: float, width: float) -> fcl.CollisionObject:
        key = (float(length), float(width))
        obj = self._ego_cache.get(key)
        if obj is None:
            obj = fcl.CollisionObject(fcl.Box(length, width, BOX_HEIGHT_M), fcl.Transform())
            self._ego_cache[key] = obj
        return obj

    @staticmethod
    def agent_objects(agents: AgentTracks) -> list[fcl.CollisionObject]:
        return [fcl.CollisionObject(fcl.Box(float(l), float(w), BOX_HEIGHT_M), fcl.Transform())
                for l, w in zip(agents.length_m, agents.width_m)]

    def check(self, inp: CollisionInputs, agent_objects: list | None = None, with_ttc: bool = True) -> CollisionResult:
        """NC and TTC of K candidates; with `with_ttc` False, TTC is left at 1 (not checked).

        Broadphase: agents out of reach of every candidate are dropped (numpy); then, compiled, bounding
        circles over all (candidate, step, agent) triples and the separating-axis test on the four
        box axes, padded by `SAT_MARGIN_M` so that it only drops pairs that are clearly apart.
        FCL decides every remaining pair, in time order, until the first collision of each
        (candidate, agent) for NC and the first counted hit of each candidate for TTC.
        """
        ag_all = inp.agents
        k_n = inp.ego_xyh.shape[0]
        n_all = len(ag_all)
        objs_all = agent_objects if agent_objects is not None else self.agent_objects(ag_all)
        ego_obj = self._ego_object(inp.ego_length_m, inp.ego_width_m)
        request = self._request
        tested = [0]

        def place(obj, x, y, h):
            obj.setTransform(fcl.Transform(np.array([np.cos(h / 2), 0.0, 0.0, np.sin(h / 2)]), np.array([x, y, 0.0])))

        def collide_with(ego_xyh, obj, x, y, h) -> bool:
            tested[0] += 1
            place(ego_obj, *ego_xyh)
            place(obj, x, y, h)
            return fcl.collide(ego_obj, obj, request, fcl.CollisionResult()) > 0

        first_all = np.full((k_n, n_all), -1, dtype=np.int64)
        ttc = np.ones(k_n)
        ttc_step = np.full(k_n, -1, dtype=np.int64)
        ignored = np.zeros(n_all, dtype=bool)
        if n_all:
            if self.cfg.ignore_agents_overlapping_at_t0:
                ignored = overlapping_at_t0(inp, lambda ego, a, t: collide_with(
                    ego, objs_all[a], ag_all.xy_m[a, t, 0], ag_all.xy_m[a, t, 1], ag_all.heading_rad[a, t]))
            ag, rows = self._agents_in_reach(inp, ignored)      # ignored agents are not in reach
            if len(rows):
                objs = [objs_all[i] for i in rows]
                box = _Boxes(inp, ag)

                def collide(ego_xyh, a, t) -> bool:
                    return collide_with(ego_xyh, objs[a], ag.xy_m[a, t, 0], ag.xy_m[a, t, 1], ag.heading_rad[a, t])

                first = self._first_collisions(inp, ag, box, collide)
                first_all[:, rows] = first
                if with_ttc:
                    self._first_ttc_hits(inp, ag, box, collide, ttc, ttc_step)
        nc, kind, fault = nc_from_first_collisions(inp, first_all, self.cfg)
        return CollisionResult(nc, first_all, kind, fault, ttc, ttc_step, ignored, tested[0])

    @staticmethod
    def _first_collisions(inp: CollisionInputs, ag: AgentTracks, box: "_Boxes", collide):
        """(K, N) first step at which FCL finds candidate k's box overlapping agent a's, -1 if never."""
        k_n, n = inp.ego_xyh.shape[0], len(ag)
        first = np.full((k_n, n), -1, dtype=np.int64)
        kk, tt, aa = _nc_candidate_pairs(np.ascontiguousarray(inp.ego_xyh), box.hl, box.hw, box.ax_t, box.ay_t,
                                         box.ah_t, box.a_hl, box.a_hw, box.reach2, box.valid_t, SAT_MARGIN_M)
        if not len(kk):
            return first
        for i0, i1 in _groups(kk * n + aa):
            k, a = int(kk[i0]), int(aa[i0])
            for i in range(i0, i1):
                t = int(tt[i])
                if collide(inp.ego_xyh[k, t], a, t):
                    first[k, a] = t
                    break
        return first

    def _first_ttc_hits(self, inp: CollisionInputs, ag: AgentTracks, box: "_Boxes", collide, ttc: np.ndarray,
                        ttc_step: np.ndarray) -> None:
        """TTC in place: 0 and the step of the first counted FCL hit of each candidate's moved-ahead boxes
        (`first_counted_ttc_hits`)."""
        k_n = inp.ego_xyh.shape[0]
        proj = ttc_projections(inp, self.ttc_cfg, self.dt)                  # (K, S, D, 3)
        steps = np.arange(proj.shape[1])[:, None] + ttc_deltas(self.ttc_cfg, self.dt)[None]   # (S, D)
        moving = inp.ego_speed_mps[:, :proj.shape[1]] >= self.ttc_cfg.min_speed_mps            # (K, S)
        kk, ss, dd, aa = _ttc_candidate_pairs(proj, steps, moving, box.hl, box.hw, box.ax_t, box.ay_t, box.ah_t,
                                              box.a_hl, box.a_hw, box.reach2, box.valid_t, SAT_MARGIN_M)
        if not len(kk):
            return
        st = steps[ss, dd]
        counted = ttc_counts(inp, kk, ss, aa, st, self.ttc_cfg, self.cfg.behind_angle_deg, ag)
        # a pair that does not count matters only before a later counted pair of its (candidate, agent)
        n = len(ag)
        order = np.arange(len(kk))
        last_counted = np.full(k_n * n, -1)
        np.maximum.at(last_counted, (kk * n + aa)[counted], order[counted])
        keep = counted | (order < last_counted[kk * n + aa])
        kk, ss, dd, aa, st, counted = kk[keep], ss[keep], dd[keep], aa[keep], st[keep], counted[keep]
        got, got_step = first_counted_ttc_hits(
            kk, ss, aa, counted, lambda i: collide(proj[kk[i], ss[i], dd[i]], int(aa[i]), int(st[i])), k_n)
        ttc[:] = got
        ttc_step[:] = got_step

    def _agents_in_reach(self, inp: CollisionInputs, ignored: np.ndarray) -> tuple[AgentTracks, np.ndarray]:
        """The agents that come within reach of some ego box (or its TTC projection) at some step:
        per step, the bounding box of all candidates' centres grown by the largest possible reach."""
        ag = inp.agents
        ego_xy = inp.ego_xyh[..., :2]
        lo, hi = ego_xy.min(axis=0), ego_xy.max(axis=0)                 # (T, 2)
        ahead = float(np.max(inp.ego_speed_mps, initial=0.0)) * max(self.ttc_cfg.deltas_s, default=0.0)
        grow = np.hypot(inp.ego_length_m, inp.ego_width_m) / 2 + np.hypot(ag.length_m, ag.width_m)[:, None] / 2 + ahead
        ax, ay = ag.xy_m[..., 0], ag.xy_m[..., 1]
        inside = (ax >= lo[:, 0] - grow) & (ax <= hi[:, 0] + grow) & (ay >= lo[:, 1] - grow) & (ay <= hi[:, 1] + grow)
        inside &= ag.valid
        rows = np.flatnonzero(inside.any(axis=1) & ~ignored)
        return ag.subset(rows), rows
