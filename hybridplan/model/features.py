"""Model inputs from an observed `Scene`: a BEV raster (dense branch) and padded tokens (sparse).

Everything is in the ego frame at t0 (x forward, y left, metres). The raster is drawn with PIL
(polygons and lines in C), the polylines are resampled in one vectorised `np.interp`, so one
scene takes about 1–2 ms. Only `scene_targets` reads the ground truth; `scene_features` reads
the observation alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from PIL import Image, ImageDraw

from hybridplan.geometry import box_corners
from hybridplan.model.config import FeatureConfig
from hybridplan.scene import AGENT_FUTURE_STEPS, DT_S, AgentType, Command, LightState, PolylineType, Scene

RASTER_CHANNELS = ("drivable", "centerline", "lane_boundary", "road_edge", "stop_line_light", "agent_box",
                   "agent_speed", "ego_history")
LIGHT_VALUE = {LightState.RED: 255, LightState.YELLOW: 170, LightState.GREEN: 85, LightState.UNKNOWN: 40}
"""Stop lines are drawn in the `stop_line_light` channel with their light's state at t0 as intensity."""
NO_LIGHT = len(LightState)
"""Map-token light code of a polyline whose lane no light governs (LightState codes are below it)."""
EGO_DIM = 22
AGENT_HISTORY = 3
"""Past object positions (at -1.5, -1.0, -0.5 s) in each object token, relative to its t0 position."""
OBJECT_DIM = 8 + len(AgentType) + 3 * AGENT_HISTORY
NUM_POLYLINE_TYPES = len(PolylineType)
POSITION_SCALE_M = 32.0
"""Token positions are divided by this so that the raster area maps to about [-1, 1]."""
POSE_STEPS = np.arange(5, 41, 5)
"""Indices of the 0.5 .. 4 s pose times in the 0.1 s agent futures."""
RULE_KEY = "objects_rule_xy"
"""Batch key of the object slots' lane-following forecasts at the pose times (B, max_objects, 8, 2): the
base of the learned agent forecasts where `ForecastConfig.base` is "lane_following"."""


@dataclass(frozen=True)
class SceneFeatures:
    """Model inputs of one scene (numpy, ego frame). Masks are True where a slot holds data."""

    raster: np.ndarray       # (C, H, W) uint8, channels RASTER_CHANNELS
    ego: np.ndarray          # (EGO_DIM,) float32, see ego_vector
    command: int             # Command code 0..3
    objects: np.ndarray      # (max_objects, OBJECT_DIM) float32
    objects_mask: np.ndarray  # (max_objects,) bool
    map_points: np.ndarray   # (max_polylines, points, 2) float32, xy / POSITION_SCALE_M
    map_type: np.ndarray     # (max_polylines,) int64 PolylineType
    map_light: np.ndarray    # (max_polylines,) int64 LightState at t0 of the light governing the lane, or NO_LIGHT
    map_mask: np.ndarray     # (max_polylines,) bool


@dataclass(frozen=True)
class SceneTargets:
    """Training and evaluation targets of one scene (from the ground truth)."""

    future_xyh: np.ndarray   # (8, 3) float32 human future poses, ego frame
    agent_boxes: np.ndarray  # (A, 8, 4) float32 x, y, heading, valid of agents at the pose times
    agent_size: np.ndarray   # (A, 2) float32 length, width
    agent_mask: np.ndarray   # (A,) bool


def ego_vector(scene: Scene) -> np.ndarray:
    """Ego status: history xy / 10 m, headings, speeds / 10 m/s, accels / 3 m/s², size."""
    e = scene.ego
    return np.concatenate([
        e.history_xy_m.reshape(-1) / 10.0, e.history_heading_rad, e.history_speed_mps / 10.0,
        e.history_accel_mps2 / 3.0, [e.length_m / 5.0, e.width_m / 2.0]]).astype(np.float32)


@dataclass(frozen=True)
class Polylines:
    """Typed map polylines as `MapData.polylines` defines them, with the t0 light state of each
    polyline's lane (`NO_LIGHT` where none governs it)."""

    xy_m: list[np.ndarray]
    kind: list[int]
    light: list[int]


def _polylines(scene: Scene) -> Polylines:
    lights: dict[int, int] = {}
    for tl in scene.map.traffic_lights:  # a lane governed by several lights takes the most restrictive
        lights[tl.lane_id] = min(lights.get(tl.lane_id, NO_LIGHT), int(tl.state))
    xys, kinds, codes = [], [], []
    for lane in scene.map.lanes:
        xys += [lane.center_xy_m, lane.left_xy_m, lane.right_xy_m]
        kinds += [PolylineType.CENTERLINE,
                  PolylineType.LEFT_BOUNDARY if lane.left_id >= 0 else PolylineType.ROAD_EDGE,
                  PolylineType.RIGHT_BOUNDARY if lane.right_id >= 0 else PolylineType.ROAD_EDGE]
        codes += [lights.get(lane.id, NO_LIGHT)] * 3
    for light in scene.map.traffic_lights:
        xys.append(light.stop_line_xy_m)
        kinds.append(PolylineType.STOP_LINE)
        codes.append(int(light.state))
    for stop in scene.map.stop_lines_xy_m:
        xys.append(stop)
        kinds.append(PolylineType.STOP_LINE)
        codes.append(NO_LIGHT)
    return Polylines(xys, [int(k) for k in kinds], codes)


def resample_polylines(xys: list[np.ndarray], points: int, max_length_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Cut polylines into pieces ≤ `max_length_m` and resample each at `points` equally spaced points.

    Returns the pieces (P, points, 2) and the index of the source polyline of each piece. All
    polylines are joined into one arc-length axis (a 1 m gap between them) so a single
    `np.interp` call resamples everything.
    """
    if not xys:
        return np.zeros((0, points, 2)), np.zeros(0, np.int64)
    counts = np.array([len(p) for p in xys])
    verts = np.concatenate(xys)
    seg = np.linalg.norm(np.diff(verts, axis=0), axis=1)
    ends = np.cumsum(counts) - 1
    seg[ends[:-1]] = 1.0
    s = np.concatenate([[0.0], np.cumsum(seg)])
    starts = np.concatenate([[0], ends[:-1] + 1])
    s0, s1 = s[starts], s[ends]
    length = s1 - s0
    pieces = np.maximum(1, np.ceil(length / max_length_m).astype(np.int64))
    src = np.repeat(np.arange(len(xys)), pieces)
    j = np.arange(len(src)) - np.repeat(np.cumsum(pieces) - pieces, pieces)
    step = (length / pieces)[src]
    frac = np.linspace(0.0, 1.0, points)
    q = s0[src][:, None] + (j[:, None] + frac[None, :]) * step[:, None]
    q = np.minimum(q, s1[src][:, None])
    x = np.interp(q.reshape(-1), s, verts[:, 0]).reshape(q.shape)
    y = np.interp(q.reshape(-1), s, verts[:, 1]).reshape(q.shape)
    return np.stack([x, y], axis=-1), src


class Rasterizer:
    """Draws the BEV channels of a scene with PIL; see `RasterConfig` for the covered area."""

    def __init__(self, config: FeatureConfig):
        r = config.raster
        self.size = r.size_px
        self.res_m = r.extent_m / r.size_px
        self.x_min_m = -r.extent_m / 2 + r.forward_shift_m
        self.y_max_m = r.extent_m / 2
        self.speed_scale = r.speed_scale_mps

    def to_pixels(self, xy_m: np.ndarray) -> np.ndarray:
        """Ego-frame points (..., 2) to PIL pixel coordinates (column from x, row from -y)."""
        u = (xy_m[..., 0] - self.x_min_m) / self.res_m - 0.5
        v = (self.y_max_m - xy_m[..., 1]) / self.res_m - 0.5
        return np.stack([u, v], axis=-1)

    def _flat_pixels(self, xys: list[np.ndarray]) -> list[list[float]]:
        """Pixel coordinates of many polylines as flat [u0, v0, u1, v1, ...] lists (one transform)."""
        flat = self.to_pixels(np.concatenate(xys)).reshape(-1).tolist()
        ends = np.cumsum([2 * len(p) for p in xys]).tolist()
        return [flat[a:b] for a, b in zip([0] + ends[:-1], ends)]

    def __call__(self, scene: Scene, polylines: Polylines | None = None) -> np.ndarray:
        n = self.size
        images = [Image.new("L", (n, n), 0) for _ in RASTER_CHANNELS]
        draws = [ImageDraw.Draw(im) for im in images]
        lines = polylines if polylines is not None else _polylines(scene)
        lanes = scene.map.lanes
        if lanes:
            for flat in self._flat_pixels([np.concatenate([ln.left_xy_m, ln.right_xy_m[::-1]]) for ln in lanes]):
                draws[0].polygon(flat, fill=255)
        channel = {PolylineType.CENTERLINE: 1, PolylineType.LEFT_BOUNDARY: 2, PolylineType.RIGHT_BOUNDARY: 2,
                   PolylineType.ROAD_EDGE: 3, PolylineType.STOP_LINE: 4}
        if lines.xy_m:
            for flat, kind, light in zip(self._flat_pixels(lines.xy_m), lines.kind, lines.light):
                fill = LIGHT_VALUE.get(light, 255) if kind == PolylineType.STOP_LINE else 255
                draws[channel[kind]].line(flat, fill=fill, width=2 if kind == PolylineType.STOP_LINE else 1)
        a = scene.agents
        if len(a):
            corners = self.to_pixels(box_corners(a.xy_m, a.heading_rad, a.length_m, a.width_m))
            speed = np.clip(np.linalg.norm(a.velocity_mps, axis=1) / self.speed_scale, 0, 1)
            for box, v in zip(corners, speed):
                flat = box.reshape(-1).tolist()
                draws[5].polygon(flat, fill=255)
                draws[6].polygon(flat, fill=int(round(40 + 215 * v)))
        e = scene.ego
        draws[7].line(self.to_pixels(e.history_xy_m).reshape(-1).tolist(), fill=128, width=2)
        ego_box = box_corners(np.zeros((1, 2)), np.zeros(1), np.array([e.length_m]), np.array([e.width_m]))
        draws[7].polygon(self.to_pixels(ego_box[0]).reshape(-1).tolist(), fill=255)
        return np.stack([np.asarray(im, dtype=np.uint8) for im in images])


class FeatureExtractor:
    """Scene → `SceneFeatures` (and `SceneTargets` for training), per `FeatureConfig`."""

    def __init__(self, config: FeatureConfig):
        self.config = config
        self.rasterizer = Rasterizer(config)
        self._rule = None

    def object_order(self, scene: Scene) -> np.ndarray:
        """Rows of `scene.agents` in the object slots: the nearest `max_objects`, nearest first."""
        a = scene.agents
        return np.argsort(np.linalg.norm(a.xy_m, axis=1), kind="stable")[: self.config.tokens.max_objects]

    @property
    def rule(self):
        """The scorer's lane-following forecaster (`scoring.forecast`) at its defaults: the model's input
        does not move with the scoring config."""
        from hybridplan.scoring.forecast import LaneFollowingForecaster

        if self._rule is None:
            self._rule = LaneFollowingForecaster()
        return self._rule

    def rule_forecasts(self, scene: Scene, tracks=None) -> np.ndarray:
        """(max_objects, AGENT_FUTURE_STEPS, 2) float32: the `rule` forecast of the agent in each object slot
        at 0.1 s from t0 (ego frame), zeros in empty slots. It reads only the observation: boxes,
        velocities and histories at t0 and the map. `tracks`: that forecast of every agent of the scene
        already made (an `AgentTracks`, one row per agent in agent order, AGENT_FUTURE_STEPS at DT_S:
        the rank scorer's, when it forecasts with the same rule), else it is made here."""
        out = np.zeros((self.config.tokens.max_objects, AGENT_FUTURE_STEPS, 2), np.float32)
        n = len(scene.agents)
        if tracks is None:
            if not n:
                return out
            tracks = self.rule.forecast(scene.agents, AGENT_FUTURE_STEPS, DT_S, map_data=scene.map)
        elif tracks.xy_m.shape[:2] != (n, AGENT_FUTURE_STEPS) or not np.array_equal(tracks.agent_index, np.arange(n)):
            raise ValueError(f"rule tracks: expected one row per agent ({n}) in agent order with {AGENT_FUTURE_STEPS} "
                             f"steps, got shape {tracks.xy_m.shape} and agent_index {tracks.agent_index.tolist()}")
        if n:
            order = self.object_order(scene)
            out[:len(order)] = tracks.xy_m[order]
        return out

    def objects(self, scene: Scene) -> tuple[np.ndarray, np.ndarray]:
        t = self.config.tokens
        out = np.zeros((t.max_objects, OBJECT_DIM), np.float32)
        mask = np.zeros(t.max_objects, bool)
        a = scene.agents
        if len(a):
            order = self.object_order(scene)
            k = len(order)
            h = a.heading_rad[order]
            out[:k, 0:2] = a.xy_m[order] / POSITION_SCALE_M
            out[:k, 2] = np.cos(h)
            out[:k, 3] = np.sin(h)
            out[:k, 4] = a.length_m[order] / 5.0
            out[:k, 5] = a.width_m[order] / 2.0
            out[:k, 6:8] = a.velocity_mps[order] / 10.0
            out[np.arange(k), 8 + a.type[order]] = 1.0
            past = a.history_xy_m[order, :AGENT_HISTORY] - a.xy_m[order, None]
            ok = a.history_valid[order, :AGENT_HISTORY]
            hist = 8 + len(AgentType)
            out[:k, hist:hist + 2 * AGENT_HISTORY] = (np.where(ok[..., None], past, 0.0) / 10.0).reshape(k, -1)
            out[:k, hist + 2 * AGENT_HISTORY:] = ok
            mask[:k] = True
        return out, mask

    def map_tokens(self, polylines: Polylines) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        t = self.config.tokens
        pts = np.zeros((t.max_polylines, t.points_per_polyline, 2), np.float32)
        kinds = np.zeros(t.max_polylines, np.int64)
        lights = np.full(t.max_polylines, NO_LIGHT, np.int64)
        mask = np.zeros(t.max_polylines, bool)
        pieces, src = resample_polylines(polylines.xy_m, t.points_per_polyline, t.polyline_max_length_m)
        if len(pieces):
            dist = np.linalg.norm(pieces, axis=-1).min(axis=1)
            k = min(t.max_polylines, len(pieces))
            order = np.argsort(dist, kind="stable")[:k]
            pts[:k] = pieces[order] / POSITION_SCALE_M
            kinds[:k] = np.asarray(polylines.kind)[src[order]]
            lights[:k] = np.asarray(polylines.light)[src[order]]
            mask[:k] = True
        return pts, kinds, lights, mask

    def __call__(self, scene: Scene) -> SceneFeatures:
        polylines = _polylines(scene)
        objects, objects_mask = self.objects(scene)
        map_points, map_type, map_light, map_mask = self.map_tokens(polylines)
        return SceneFeatures(self.rasterizer(scene, polylines), ego_vector(scene), int(scene.command),
                             objects, objects_mask, map_points, map_type, map_light, map_mask)

    def targets(self, scene: Scene) -> SceneTargets:
        truth = scene.require_truth()
        k = self.config.tokens.max_collision_agents
        boxes = np.zeros((k, 8, 4), np.float32)
        size = np.ones((k, 2), np.float32)
        mask = np.zeros(k, bool)
        a = scene.agents
        if len(a):
            order = np.argsort(np.linalg.norm(a.xy_m, axis=1), kind="stable")[:k]
            n = len(order)
            fut = truth.agent_futures
            boxes[:n, :, 0:2] = fut.xy_m[order][:, POSE_STEPS]
            boxes[:n, :, 2] = fut.heading_rad[order][:, POSE_STEPS]
            boxes[:n, :, 3] = fut.valid[order][:, POSE_STEPS]
            size[:n, 0] = a.length_m[order]
            size[:n, 1] = a.width_m[order]
            mask[:n] = True
        return SceneTargets(truth.ego_future_xyh.astype(np.float32), boxes, size, mask)


FEATURE_KEYS = ("raster", "ego", "command", "objects", "objects_mask", "map_points", "map_type", "map_light",
                "map_mask")
TARGET_KEYS = ("future_xyh", "agent_boxes", "agent_size", "agent_mask")


def collate(features: list[SceneFeatures], targets: list[SceneTargets] | None = None) -> dict[str, torch.Tensor]:
    """Stack per-scene arrays into a batch dict of tensors (raster stays uint8)."""
    out = {key: torch.from_numpy(np.stack([getattr(f, key) for f in features])) for key in FEATURE_KEYS}
    if targets is not None:
        out.update({key: torch.from_numpy(np.stack([getattr(t, key) for t in targets])) for key in TARGET_KEYS})
    return out


_EGO_Y = [1, 3, 5, 7]
_EGO_HEADING = [8, 9, 10, 11]
_OBJECT_NEGATE = [1, 3, 7] + [8 + len(AgentType) + 2 * i + 1 for i in range(AGENT_HISTORY)]
"""Object feature columns that change sign under y → -y: y, sin(heading), vy and the history y's."""


def mirror_batch(batch: dict[str, torch.Tensor], flip: torch.Tensor) -> dict[str, torch.Tensor]:
    """Mirror the samples where `flip` (B,) is True left-right: y → -y and heading → -heading in every
    input and target, LEFT ↔ RIGHT command, left ↔ right lane boundaries, the raster's rows reversed
    (its y range is symmetric about the ego). Returns a new dict; unflipped rows are unchanged."""
    if not bool(flip.any()):
        return batch
    out = dict(batch)

    def rows(x: torch.Tensor) -> torch.Tensor:
        return flip.view(-1, *([1] * (x.dim() - 1)))

    out["raster"] = torch.where(rows(batch["raster"]), batch["raster"].flip(2), batch["raster"])
    sign = torch.ones(batch["ego"].shape[-1], dtype=batch["ego"].dtype, device=flip.device)
    sign[_EGO_Y + _EGO_HEADING] = -1.0
    out["ego"] = torch.where(rows(batch["ego"]), batch["ego"] * sign, batch["ego"])
    swap = torch.tensor([int(Command.RIGHT), int(Command.STRAIGHT), int(Command.LEFT), int(Command.UNKNOWN)],
                        device=flip.device)
    out["command"] = torch.where(flip, swap[batch["command"]], batch["command"])
    sign = torch.ones(batch["objects"].shape[-1], dtype=batch["objects"].dtype, device=flip.device)
    sign[_OBJECT_NEGATE] = -1.0
    out["objects"] = torch.where(rows(batch["objects"]), batch["objects"] * sign, batch["objects"])
    yflip = torch.tensor([1.0, -1.0], device=flip.device)
    out["map_points"] = torch.where(rows(batch["map_points"]), batch["map_points"] * yflip, batch["map_points"])
    kinds = torch.arange(NUM_POLYLINE_TYPES, device=flip.device)
    kinds[PolylineType.LEFT_BOUNDARY], kinds[PolylineType.RIGHT_BOUNDARY] = (PolylineType.RIGHT_BOUNDARY,
                                                                            PolylineType.LEFT_BOUNDARY)
    out["map_type"] = torch.where(rows(batch["map_type"]), kinds[batch["map_type"]], batch["map_type"])
    if "future_xyh" in batch:
        s = torch.tensor([1.0, -1.0, -1.0], device=flip.device)
        out["future_xyh"] = torch.where(rows(batch["future_xyh"]), batch["future_xyh"] * s, batch["future_xyh"])
    if "agent_boxes" in batch:
        s = torch.tensor([1.0, -1.0, -1.0, 1.0], device=flip.device)
        out["agent_boxes"] = torch.where(rows(batch["agent_boxes"]), batch["agent_boxes"] * s, batch["agent_boxes"])
    for key in ("cand_xy", "own_xy", RULE_KEY):  # scored candidates (sub-score targets, own modes), rule forecasts
        if key in batch:
            out[key] = torch.where(rows(batch[key]), batch[key] * yflip, batch[key])
    return out
