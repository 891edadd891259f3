"""Seeded fuzzing of `HybridPlanner.plan()` with perturbed real and synthetic scenes.

    python scripts/fuzz.py [--scenes 2500] [--seed 20261216] [--seconds 900] [--real 40] [--data DIR]

Each scene is a real (CommonRoad) or synthetic scene with one to three perturbations: maps shifted
sideways or rotated, lanes reversed, empty or degenerate maps, huge or zero speeds, odd boxes,
crowds, accelerating agent histories, standing followers behind the ego, entry lanes (cars that
may enter), noisy headings, NaN/inf fields, previous plans of every kind. A scene the `Scene` types
reject (`SceneValidationError`) counts as rejected, not planned.
Counted: crashes (any other exception), plans of a wrong shape or with NaN, and implausible plans
without a flag: the output ends more than 1 m behind the start along the t0 heading, turns more
than 90 deg between poses 0.5 s apart, or moves backwards against its own heading, with neither
`unsafe` set nor an `implausible…` fallback saying so. The check is written apart from the
planner's own plausibility gate on purpose. Prints a summary and, as its last line, one JSON
object. Stops at `--scenes` or `--seconds`.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hybridplan import HybridPlanner  # noqa: E402
from hybridplan.config import default_data_dir  # noqa: E402
from hybridplan.data import synthetic  # noqa: E402
from hybridplan.scene import HISTORY_TIMES_S, Command, Lane, Scene, SceneValidationError  # noqa: E402

SEED = 20261216


def _lanes(scene: Scene, lanes) -> Scene:
    ids = {lane.id for lane in lanes}
    return replace(scene, map=replace(scene.map, lanes=tuple(lanes), entry_lane_ids=scene.map.entry_lane_ids & ids))


def _move(lane: Lane, fn) -> Lane:
    return replace(lane, left_xy_m=fn(lane.left_xy_m), right_xy_m=fn(lane.right_xy_m), center_xy_m=fn(lane.center_xy_m))


def shift_map(scene, rng):
    d = np.array([rng.uniform(-20.0, 20.0) * (rng.random() < 0.3), rng.uniform(-6.0, 6.0)])
    return _lanes(scene, [_move(lane, lambda xy: xy + d) for lane in scene.map.lanes])


def rotate_map(scene, rng):
    a = rng.choice([np.pi, np.pi / 2, -np.pi / 2, rng.uniform(-np.pi, np.pi)])
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return _lanes(scene, [_move(lane, lambda xy: xy @ rot.T) for lane in scene.map.lanes])


def reverse_lanes(scene, rng):
    flip = [replace(lane, left_xy_m=lane.right_xy_m[::-1], right_xy_m=lane.left_xy_m[::-1],
                    center_xy_m=lane.center_xy_m[::-1], successors=lane.predecessors, predecessors=lane.successors)
            if rng.random() < 0.7 else lane for lane in scene.map.lanes]
    return _lanes(scene, flip)


def empty_map(scene, rng):
    return _lanes(scene, [])


def degenerate_lanes(scene, rng):
    """Lanes squashed to a point or to a line (zero-area polygons)."""
    def squash(lane):
        c = lane.center_xy_m
        if rng.random() < 0.5:
            return replace(lane, left_xy_m=np.repeat(c[:1], 2, 0), right_xy_m=np.repeat(c[:1], 2, 0),
                           center_xy_m=np.repeat(c[:1], 2, 0))
        return replace(lane, left_xy_m=c, right_xy_m=c)
    return _lanes(scene, [squash(lane) if rng.random() < 0.5 else lane for lane in scene.map.lanes])


def huge_speed(scene, rng):
    v = float(rng.choice([0.0, 60.0, 120.0, 400.0]))
    ego = replace(scene.ego, history_speed_mps=np.full(4, v), history_accel_mps2=np.full(4, rng.uniform(-20, 20)))
    agents = replace(scene.agents, velocity_mps=scene.agents.velocity_mps * rng.choice([0.0, 10.0, 100.0]))
    return replace(scene, ego=ego, agents=agents, speed_limit_mps=float(rng.choice([0.1, 13.9, 500.0])))


def odd_boxes(scene, rng):
    n = len(scene.agents)
    size = rng.choice([0.01, 0.5, 50.0], size=(n, 2))
    agents = replace(scene.agents, length_m=size[:, 0], width_m=size[:, 1])
    if n:  # one agent on top of the ego
        xy = scene.agents.xy_m.copy()
        xy[0] = rng.normal(0.0, 1.0, 2)
        agents = replace(agents, xy_m=xy, history_xy_m=np.repeat(xy[:, None], 4, axis=1),
                         history_valid=np.ones((n, 4), bool))
    ego = replace(scene.ego, length_m=float(rng.choice([0.5, 4.8, 30.0])), width_m=float(rng.choice([0.3, 1.9, 8.0])))
    return replace(scene, agents=agents, ego=ego)


def crowd(scene, rng):
    n = int(rng.integers(50, 200))
    from hybridplan.scene import Agents
    extra = Agents(np.arange(10_000, 10_000 + n), rng.integers(0, 8, n), rng.uniform(-60, 60, (n, 2)),
                   rng.uniform(-np.pi, np.pi, n), rng.uniform(0.5, 6.0, n), rng.uniform(0.5, 2.5, n),
                   rng.normal(0.0, 5.0, (n, 2)))
    return replace(scene, agents=scene.agents.concat(extra))


def accelerating_history(scene, rng):
    """Every agent's history redrawn along its heading with a random acceleration (−8..8 m/s²), so the
    rank scorer's accelerating-crosser rows get every kind of input."""
    a = scene.agents
    n = len(a)
    if not n:
        return scene
    t = HISTORY_TIMES_S
    d = np.stack([np.cos(a.heading_rad), np.sin(a.heading_rad)], axis=-1)
    v0 = np.linalg.norm(a.velocity_mps, axis=1)
    s = v0[:, None] * t[None] + 0.5 * rng.uniform(-8.0, 8.0, n)[:, None] * t[None] ** 2
    agents = replace(a, history_xy_m=a.xy_m[:, None] + s[..., None] * d[:, None],
                     history_heading_rad=np.repeat(a.heading_rad[:, None], len(t), axis=1),
                     history_valid=np.ones((n, len(t)), bool))
    return replace(scene, agents=agents)


def standing_followers(scene, rng):
    """One to three vehicles standing behind the ego near its line, some overlapping it, some odd-sized
    (the rank scorer's standing-follower rows)."""
    from hybridplan.scene import Agents
    n = int(rng.integers(1, 4))
    xy = np.column_stack([rng.uniform(-14.0, 0.5, n), rng.normal(0.0, 1.0, n)])
    extra = Agents(np.arange(20_000, 20_000 + n), rng.choice([0, 1, 2, 3, 5], n), xy, rng.normal(0.0, 0.3, n),
                   rng.choice([0.01, 4.5, 30.0], n), rng.choice([0.01, 1.8, 5.0], n), rng.normal(0.0, 0.03, (n, 2)))
    return replace(scene, agents=scene.agents.concat(extra))


def entry_lanes(scene, rng):
    """Random lanes marked as entries where road users were seen entering (the rank scorer puts cars there)."""
    ids = [lane.id for lane in scene.map.lanes if rng.random() < 0.5]
    return replace(scene, map=replace(scene.map, entry_lane_ids=frozenset(ids)))


def noisy_heading(scene, rng):
    h = scene.ego.history_heading_rad + rng.normal(0.0, rng.choice([0.1, 1.0, 3.0]), 4)
    return replace(scene, ego=replace(scene.ego, history_heading_rad=h), command=Command(int(rng.integers(0, 4))))


def non_finite(scene, rng):
    """A NaN or inf in one field: the Scene types must reject it."""
    bad = float(rng.choice([np.nan, np.inf, -np.inf]))
    pick = int(rng.integers(0, 4))
    if pick == 0:
        xy = scene.ego.history_xy_m.copy()
        xy[-1, 0] = bad
        return replace(scene, ego=replace(scene.ego, history_xy_m=xy))
    if pick == 1 and len(scene.agents):
        v = scene.agents.velocity_mps.copy()
        v[0, 1] = bad
        return replace(scene, agents=replace(scene.agents, velocity_mps=v))
    if pick == 2 and scene.map.lanes:
        lane = scene.map.lanes[0]
        c = lane.center_xy_m.copy()
        c[0, 0] = bad
        return _lanes(scene, [replace(lane, center_xy_m=c), *scene.map.lanes[1:]])
    return replace(scene, speed_limit_mps=bad)


PERTURBATIONS = {f.__name__: f for f in (shift_map, rotate_map, reverse_lanes, empty_map, degenerate_lanes, huge_speed,
                                         odd_boxes, crowd, accelerating_history, standing_followers, entry_lanes,
                                         noisy_heading, non_finite)}


def previous_plan(rng, plan: np.ndarray | None):
    """None, this planner's last plan, random poses, or a plan with NaN."""
    kind = rng.integers(0, 4)
    if kind == 0 or plan is None:
        return None, "none"
    if kind == 1:
        return plan, "last"
    if kind == 2:
        return rng.normal(0.0, 20.0, (8, 3)), "random"
    bad = plan.copy()
    bad[rng.integers(0, 8), rng.integers(0, 3)] = np.nan
    return bad, "nan"


def implausible(plan: np.ndarray, scene: Scene) -> bool:
    """The fuzzer's own check of an output plan (see the module docstring)."""
    h0 = float(scene.ego.history_heading_rad[-1])
    u = np.array([np.cos(h0), np.sin(h0)])
    rel = plan[:, :2] - scene.ego.history_xy_m[-1]
    if rel[-1] @ u < -1.0:
        return True
    heads = np.concatenate([[h0], plan[:, 2]])
    if np.any(np.abs((np.diff(heads) + np.pi) % (2 * np.pi) - np.pi) > np.pi / 2):
        return True
    steps = np.diff(np.vstack([np.zeros(2), rel]), axis=0)
    along = steps[:, 0] * np.cos(plan[:, 2]) + steps[:, 1] * np.sin(plan[:, 2])
    return bool(np.any(along < -0.5))


def base_scenes(data: Path | None, n_real: int) -> list[Scene]:
    scenes = synthetic.all_scenes()
    if data is not None and data.is_dir() and n_real > 0:
        from hybridplan.data.commonroad import spread_scenes

        scenes += spread_scenes(data, n_real, per_file=2)
    return scenes


def run(n_scenes: int, seed: int = SEED, seconds: float = 900.0, data: Path | None = None, n_real: int = 40,
        planners: dict[str, HybridPlanner] | None = None) -> dict:
    """Fuzz `n_scenes` scenes (or until `seconds`); returns the counts."""
    rng = np.random.default_rng(seed)
    planners = planners or {"full": HybridPlanner.from_config(),
                            "rules": HybridPlanner.from_config(overrides=["model.enabled=false"])}
    bases = base_scenes(data, n_real)
    counts: Counter = Counter()
    used: Counter = Counter()
    fallbacks: Counter = Counter()
    examples: list[str] = []
    last: dict[str, np.ndarray] = {}
    t0 = time.perf_counter()
    for k in range(n_scenes):
        if time.perf_counter() - t0 > seconds:
            counts["stopped_at_time_limit"] = 1
            break
        base = bases[int(rng.integers(0, len(bases)))].observation()
        names = list(rng.choice(list(PERTURBATIONS), size=int(rng.integers(1, 4)), replace=False))
        tag = f"#{k} {base.scene_id} {'+'.join(names)}"
        try:
            scene = base
            for name in names:
                scene = PERTURBATIONS[name](scene, rng)
                used[name] += 1
        except SceneValidationError:
            counts["rejected_by_scene_types"] += 1
            continue
        name = "rules" if rng.random() < 0.3 else "full"
        previous, prev_kind = previous_plan(rng, last.get(name))
        counts["planned"] += 1
        try:
            result = planners[name].plan(scene, previous)
        except Exception as exc:
            counts["crashes"] += 1
            examples.append(f"crash {tag} prev={prev_kind}: {type(exc).__name__}: {exc}"[:300])
            continue
        plan = result.trajectory_xyh
        if plan.shape != (8, 3) or not np.all(np.isfinite(plan)):
            counts["nan_or_bad_shape"] += 1
            examples.append(f"nan {tag}")
            continue
        last[name] = plan
        flagged = result.unsafe or any(f.startswith("implausible") for f in result.fallbacks)
        if implausible(plan, scene):
            counts["implausible_flagged" if flagged else "implausible_unflagged"] += 1
            tags = ",".join(sorted({f.split(":")[0] for f in result.fallbacks}))
            note = f"flagged {tags}" if flagged else "UNFLAGGED"
            examples.append(f"implausible ({note}) {tag} {result.anchor_source[result.chosen_index]} "
                            f"smoothed={result.smoothed}: {np.round(plan, 1).tolist()}"[:400])
        counts["unsafe"] += result.unsafe
        counts["chose_brake"] += result.anchor_source[result.chosen_index] == "brake"
        fallbacks.update({f.split(":")[0] for f in result.fallbacks})
    wall = time.perf_counter() - t0
    return {"seed": seed, "scenes": sum(counts[c] for c in ("planned", "rejected_by_scene_types")),
            "wall_s": round(wall, 1), **{c: counts[c] for c in ("planned", "rejected_by_scene_types", "crashes",
                                                                   "nan_or_bad_shape", "implausible_unflagged",
                                                                   "implausible_flagged", "unsafe", "chose_brake",
                                                                   "stopped_at_time_limit")},
            "perturbations": dict(sorted(used.items())), "fallbacks": dict(sorted(fallbacks.items())),
            "examples": examples[:20]}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenes", type=int, default=2500)
    p.add_argument("--seed", type=int, default=SEED)
    p.add_argument("--seconds", type=float, default=900.0, help="stop after this long (the count says how far)")
    p.add_argument("--real", type=int, default=40, help="real scenes to perturb besides the synthetic ones")
    p.add_argument("--data", default=str(default_data_dir()))
    args = p.parse_args()
    out = run(args.scenes, args.seed, args.seconds, Path(args.data), args.real)
    for key in ("scenes", "planned", "rejected_by_scene_types", "crashes", "nan_or_bad_shape", "implausible_unflagged",
                "implausible_flagged", "unsafe", "chose_brake", "wall_s"):
        print(f"{key:<26}{out[key]}")
    for line in out["examples"]:
        print("  " + line)
    print(json.dumps(out))
    return 1 if out["crashes"] or out["nan_or_bad_shape"] or out["implausible_unflagged"] else 0


if __name__ == "__main__":
    sys.exit(main())
