"""Ego-versus-agent collisions over time with python-fcl: NC with NAVSIM's at-fault rules, and TTC.

Each ego state and each agent state is a tall FCL box (2D test: H = 100 m, all at z = 0).
A numpy broadphase over all (candidate, step, agent) triples keeps the pairs that the ego
box's own axes do not separate (a conservative test: the agent box's extent projected on the
ego's length and width axes); FCL's box-box narrowphase decides those, in time order, stopping at the first
collision of each (candidate, agent) for NC and at the first counted hit of each candidate for
TTC. Nothing but the decision for a pair comes from anything other than FCL; the front-bumper
test of the classification is an exact segment-versus-box clip in numpy.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import fcl
import numpy as np

from hybridplan.scene import AgentType
from hybridplan.scoring.agents import VEHICLE_LIKE, AgentTracks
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
    ang = np.arctan2(d[..., 1], d[..., 0]) - ego_heading
    return np.degrees(np.abs((ang + np.pi) % (2 * np.pi) - np.pi))


def segment_hits_box(p0: np.ndarray, p1: np.ndarray, centre: np.ndarray, heading: float, length: float,
                     width: float) -> bool:
    """Whether segment p0-p1 meets the closed box (Liang-Barsky clip in the box frame)."""
    c, s = np.cos(heading), np.sin(heading)
    rot = np.array([[c, s], [-s, c]])
    a = rot @ (p0 - centre)
    b = rot @ (p1 - centre)
    d = b - a
    t0, t1 = 0.0, 1.0
    for axis, half in ((0, length / 2.0), (1, width / 2.0)):
        for sign in (-1.0, 1.0):
            p = sign * d[axis]
            q = half - sign * a[axis]
            if p == 0.0:
                if q < 0:
                    return False
                continue
            r = q / p
            if p < 0:
                t0 = max(t0, r)
            else:
                t1 = min(t1, r)
            if t0 > t1:
                return False
    return True


def front_bumper(ego_xyh: np.ndarray, length: float, width: float) -> tuple[np.ndarray, np.ndarray]:
    x, y, h = ego_xyh
    c, s = np.cos(h), np.sin(h)
    f = np.array([x + c * length / 2, y + s * length / 2])
    n = np.array([-s, c]) * width / 2
    return f + n, f - n


def classify(inp: CollisionInputs, k: int, t: int, a: int, cfg: CollisionConfig) -> CollisionType:
    """NAVSIM's collision type for the first collision of candidate k with agent a at step t (spec order)."""
    ag = inp.agents
    ego = inp.ego_xyh[k, t]
    if inp.ego_speed_mps[k, t] <= cfg.stopped_ego_speed_mps:
        return CollisionType.STOPPED_EGO
    if ag.is_static[a] or ag.speed_mps[a, t] <= cfg.stopped_agent_speed_mps:
        return CollisionType.STOPPED_TRACK
    if _angle_to(ego[:2], ego[2], ag.xy_m[a, t]) > cfg.behind_angle_deg:
        return CollisionType.REAR
    p0, p1 = front_bumper(ego, inp.ego_length_m, inp.ego_width_m)
    if segment_hits_box(p0, p1, ag.xy_m[a, t], ag.heading_rad[a, t], ag.length_m[a], ag.width_m[a]):
        return CollisionType.FRONT
    return CollisionType.LATERAL


def is_at_fault(kind: CollisionType, lateral_at_fault: bool) -> bool:
    return kind in (CollisionType.STOPPED_TRACK, CollisionType.FRONT) or (
        kind == CollisionType.LATERAL and lateral_at_fault)


def collision_penalty(agent_type: int, cfg: CollisionConfig) -> float:
    """NC for an at-fault collision with an agent of this type."""
    if agent_type in VEHICLE_LIKE:
        return cfg.at_fault_score
    if agent_type == AgentType.STATIC_OBJECT:
        return cfg.static_object_score
    return 1.0


def nc_from_first_collisions(inp: CollisionInputs, first_step: np.ndarray, cfg: CollisionConfig):
    """Classify each (candidate, agent) first collision and reduce to NC per candidate."""
    k_n, n = first_step.shape
    kind = np.zeros((k_n, n), dtype=np.int64)
    fault = np.zeros((k_n, n), dtype=bool)
    nc = np.ones(k_n)
    for k, a in zip(*np.nonzero(first_step >= 0)):
        t = int(first_step[k, a])
        kd = classify(inp, int(k), t, int(a), cfg)
        kind[k, a] = kd
        if is_at_fault(kd, bool(inp.lateral_at_fault[k, t])):
            fault[k, a] = True
            nc[k] = min(nc[k], collision_penalty(int(inp.agents.type[a]), cfg))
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


def ttc_counts(inp: CollisionInputs, proj: np.ndarray, k, s, d, a, agent_step, cfg: TTCConfig,
               behind_angle_deg: float, agents: AgentTracks | None = None) -> np.ndarray:
    """Whether a hit of projected box (k, s, d) with agent a at `agent_step` counts for TTC (index arrays);
    `a` indexes `agents` (default: all of `inp.agents`)."""
    ag = inp.agents if agents is None else agents
    p = proj[k, s, d]
    ang = _angle_to(p[:, :2], p[:, 2], ag.xy_m[a, agent_step])
    counts = (ang < cfg.ahead_angle_deg) | (inp.ttc_area[k, s] & (ang <= behind_angle_deg))
    return counts & (inp.ego_speed_mps[k, s] >= cfg.min_speed_mps) & ag.valid[a, agent_step]


def _maybe_overlapping(ego_xyh: np.ndarray, half_l: float, half_w: float, agent_xy: np.ndarray,
                       agent_heading: np.ndarray, agent_half_l: np.ndarray, agent_half_w: np.ndarray) -> np.ndarray:
    """Conservative broadphase on broadcast arrays: False only where the ego's own axes separate the boxes."""
    c, sn = np.cos(ego_xyh[..., 2]), np.sin(ego_xyh[..., 2])
    dx = agent_xy[..., 0] - ego_xyh[..., 0]
    dy = agent_xy[..., 1] - ego_xyh[..., 1]
    lon = c * dx + sn * dy
    lat = c * dy - sn * dx
    phi = agent_heading - ego_xyh[..., 2]
    ca, sa = np.abs(np.cos(phi)), np.abs(np.sin(phi))
    ext_lon = agent_half_l * ca + agent_half_w * sa
    ext_lat = agent_half_l * sa + agent_half_w * ca
    return (np.abs(lon) <= half_l + ext_lon) & (np.abs(lat) <= half_w + ext_lat)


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

    def check(self, inp: CollisionInputs, agent_objects: list | None = None) -> CollisionResult:
        ag = inp.agents
        k_n, t_n = inp.ego_xyh.shape[:2]
        n = len(ag)
        objs = agent_objects if agent_objects is not None else self.agent_objects(ag)
        ego_obj = self._ego_object(inp.ego_length_m, inp.ego_width_m)
        request = self._request
        tested = 0

        def place(obj, x, y, h):
            obj.setTransform(fcl.Transform(np.array([np.cos(h / 2), 0.0, 0.0, np.sin(h / 2)]), np.array([x, y, 0.0])))

        def collide(ego_xyh, a, t) -> bool:
            nonlocal tested
            tested += 1
            place(ego_obj, *ego_xyh)
            place(objs[a], ag.xy_m[a, t, 0], ag.xy_m[a, t, 1], ag.heading_rad[a, t])
            return fcl.collide(ego_obj, objs[a], request, fcl.CollisionResult()) > 0

        first = np.full((k_n, n), -1, dtype=np.int64)
        ttc = np.ones(k_n)
        ttc_step = np.full(k_n, -1, dtype=np.int64)
        ignored = np.zeros(n, dtype=bool)
        if n:
            if self.cfg.ignore_agents_overlapping_at_t0:
                ignored = overlapping_at_t0(inp, collide)
            ag, keep_rows = self._agents_in_reach(inp, ignored)
            objs = [objs[i] for i in keep_rows]
            ignored_all, ignored = ignored, ignored[keep_rows]
            n = len(keep_rows)
            first = np.full((k_n, n), -1, dtype=np.int64)
            half_l, half_w = inp.ego_length_m / 2, inp.ego_width_m / 2
            a_hl, a_hw = ag.length_m / 2, ag.width_m / 2
            reach2 = (np.hypot(half_l, half_w) + np.hypot(a_hl, a_hw)) ** 2            # (N,)
            live = ag.valid & ~ignored[:, None]                                # (N, T)
            # broadphase 1: bounding circles, dense; 2: the ego's own axes, on the survivors
            d2 = np.sum((inp.ego_xyh[:, :, None, :2] - ag.xy_m.transpose(1, 0, 2)[None]) ** 2, axis=-1)
            kk, tt, aa = np.nonzero((d2 < reach2) & live.T[None])
            keep = _maybe_overlapping(inp.ego_xyh[kk, tt], half_l, half_w, ag.xy_m[aa, tt], ag.heading_rad[aa, tt],
                                      a_hl[aa], a_hw[aa])
            kk, tt, aa = kk[keep], tt[keep], aa[keep]
            order = np.lexsort((tt, aa, kk))
            done = np.zeros((k_n, n), dtype=bool)
            for i in order:
                k, t, a = kk[i], tt[i], aa[i]
                if done[k, a]:
                    continue
                if collide(inp.ego_xyh[k, t], a, t):
                    done[k, a] = True
                    first[k, a] = t

            proj = ttc_projections(inp, self.ttc_cfg, self.dt)
            steps = np.arange(proj.shape[1])[:, None] + ttc_deltas(self.ttc_cfg, self.dt)[None]   # (S, D)
            d2 = np.sum((proj[:, :, :, None, :2] - ag.xy_m[:, steps].transpose(1, 2, 0, 3)[None]) ** 2, axis=-1)
            kk, ss, dd, aa = np.nonzero((d2 < reach2) & live[:, steps].transpose(1, 2, 0)[None])
            st = steps[ss, dd]
            keep = _maybe_overlapping(proj[kk, ss, dd], half_l, half_w, ag.xy_m[aa, st], ag.heading_rad[aa, st],
                                      a_hl[aa], a_hw[aa])
            kk, ss, dd, aa, st = kk[keep], ss[keep], dd[keep], aa[keep], st[keep]
            keep = ttc_counts(inp, proj, kk, ss, dd, aa, st, self.ttc_cfg, self.cfg.behind_angle_deg, ag)
            kk, ss, dd, aa, st = kk[keep], ss[keep], dd[keep], aa[keep], st[keep]
            for i in np.lexsort((aa, dd, ss, kk)):
                k = kk[i]
                if ttc_step[k] >= 0:
                    continue
                if collide(proj[k, ss[i], dd[i]], aa[i], int(st[i])):
                    ttc[k] = 0.0
                    ttc_step[k] = ss[i]
            first_all = np.full((k_n, len(inp.agents)), -1, dtype=np.int64)
            first_all[:, keep_rows] = first[:, :len(keep_rows)]
            first, ignored = first_all, ignored_all
        nc, kind, fault = nc_from_first_collisions(inp, first, self.cfg)
        return CollisionResult(nc, first, kind, fault, ttc, ttc_step, ignored, tested)

    def _agents_in_reach(self, inp: CollisionInputs, ignored: np.ndarray) -> tuple[AgentTracks, np.ndarray]:
        """The agents that come within reach of some ego box (or its TTC projection) at some step:
        per step, the bounding box of all candidates' centres grown by the largest possible reach."""
        ag = inp.agents
        ego_xy = inp.ego_xyh[..., :2]
        lo, hi = ego_xy.min(axis=0), ego_xy.max(axis=0)                 # (T, 2)
        ahead = float(np.max(inp.ego_speed_mps, initial=0.0)) * max(self.ttc_cfg.deltas_s, default=0.0)
        grow = np.hypot(inp.ego_length_m, inp.ego_width_m) / 2 + np.hypot(ag.length_m, ag.width_m)[:, None] / 2 + ahead
        inside = np.all((ag.xy_m >= lo[None] - grow[..., None]) & (ag.xy_m <= hi[None] + grow[..., None]), axis=-1)
        rows = np.flatnonzero((inside & ag.valid).any(axis=1) & ~ignored)
        return ag.subset(rows), rows
