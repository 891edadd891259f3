"""`hybridplan` command line: thin wrappers over the Python API (parse, call, print).

Errors the user can fix (bad argument, file, config key or planner name, missing checkpoint, an
output folder that cannot be written) print one line naming the culprit and exit with status 2,
without a traceback. An interrupted command (Ctrl-C, SIGTERM) prints one line and exits with
128 + the signal number.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from hybridplan.config import ConfigError, default_data_dir
from hybridplan.eval.cli import count


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line (`hybridplan plan: error: ...`), exit status 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _user_errors() -> tuple[type[BaseException], ...]:
    from solvers.config import SolverConfigError

    from hybridplan.data import DataError
    from hybridplan.eval.output import EvalError
    from hybridplan.eval.planners import PlannerSpecError
    from hybridplan.scene import SceneValidationError

    errors: list[type[BaseException]] = [ConfigError, DataError, SceneValidationError, FileNotFoundError,
                                         SolverConfigError, PlannerSpecError, EvalError]
    checkpoint = sys.modules.get("hybridplan.model.checkpoint")  # not loaded: none was raised (and no torch import)
    if checkpoint is not None:
        errors.append(checkpoint.CheckpointError)
    return tuple(errors)


def _cmd_data_build(args) -> int:
    from hybridplan.config import load_config
    from hybridplan.data import DataError
    from hybridplan.data.cache import build_cache, format_summary
    from hybridplan.data.config import DataConfig

    cfg = load_config(DataConfig, args.config, args.overrides)
    for source in args.source:
        if "=" in source and not Path(source).exists():
            raise DataError(f"--source {source!r}: no such file or folder (give key=value overrides before "
                            "--source, or after --)")
    summary = build_cache(args.source, args.out, cfg, workers=args.workers, progress=not args.quiet)
    print(f"built {args.out}")
    print(format_summary(summary))
    return 0


def _figure_path(out: str) -> Path:
    """Where a figure goes, checked before any work: not a folder, its folder creatable."""
    from hybridplan.data import DataError

    path = Path(out)
    if path.is_dir():
        raise DataError(f"--out {out}: is a folder; name the image file (e.g. {path / 'plan.png'})")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DataError(f"--out {out}: cannot create its folder ({exc.strerror})") from None
    return path


def _load_one_scene(scenario: str, index: int, data_config: str | None = None):
    from hybridplan.data import DataError, load_commonroad

    if Path(scenario).is_dir():
        raise DataError(f"--scenario {scenario}: is a folder; name one CommonRoad XML file")
    scenes = load_commonroad(scenario, data_config)
    if not scenes:
        raise DataError(f"{scenario}: no samples ({scenes.report})")
    if not 0 <= index < len(scenes):
        raise DataError(f"{scenario}: --index {index} out of range (file has {len(scenes)} samples)")
    return scenes[index], len(scenes)


def _cmd_plot_scene(args) -> int:
    from hybridplan.viz import save_scene_figure

    path = _figure_path(args.out)
    scene, n = _load_one_scene(args.scenario, args.index)
    out = save_scene_figure(scene, path, title=f"{scene.scene_id}  command={scene.command.name}")
    print(f"wrote {out} (sample {args.index} of {n}; {len(scene.agents)} agents, {len(scene.map.lanes)} lanes)")
    return 0


def _plan_and_draw(scene, args) -> int:
    """Plan `scene` with the planner of `args.config` / overrides, print the table, write the figure."""
    from hybridplan.planner import HybridPlanner, format_score_table
    from hybridplan.planner_viz import save_plan_figure

    path = _figure_path(args.out)
    planner = HybridPlanner.from_config(args.config, overrides=args.overrides)
    if planner.model_error:
        print(f"hybridplan: warning: no model ({planner.model_error}); planning with the rule-based pipeline",
              file=sys.stderr)
    result = planner.plan(scene)
    print(format_score_table(result))
    out = save_plan_figure(scene, result, path, static_anchors_xyh=planner.static_anchors_xyh)
    print(f"wrote {out}")
    return 0


def _cmd_plan(args) -> int:
    _figure_path(args.out)
    scene, _ = _load_one_scene(args.scenario, args.index)
    return _plan_and_draw(scene, args)


def _cmd_demo(args) -> int:
    data = Path(args.data) if args.data else default_data_dir()
    if data.is_dir():
        from hybridplan.data import load_commonroad

        scenes = load_commonroad(data / args.scenario)
        scene = scenes[min(args.index, len(scenes) - 1)]
        print(f"demo: real scene {scene.scene_id}")
    else:
        from hybridplan.data.synthetic import junction_crossing

        scene = junction_crossing()
        print(f"demo: synthetic scene ({data} not found)")
    return _plan_and_draw(scene, args)


def _cmd_bench(args) -> int:
    from hybridplan.eval.latency import stage_latency_report

    print(stage_latency_report(args.data or str(default_data_dir()), n_scenes=args.scenes, config=args.config))
    return 0


def _cmd_eval(args) -> int:
    from hybridplan.eval.cli import run_eval

    return run_eval(args)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="hybridplan", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    data = sub.add_parser("data", help="dataset tools").add_subparsers(dest="data_command", required=True)
    b = data.add_parser("build", help="convert folders of CommonRoad files (2018b, 2020a) into a dataset cache")
    b.add_argument("--source", required=True, nargs="+", help="CommonRoad XML files or folders, one or more")
    b.add_argument("--out", required=True, help="cache folder to write")
    b.add_argument("--workers", type=int, default=2)
    b.add_argument("--config", default=None, help="data config YAML (default: built-in defaults = configs/data.yaml)")
    b.add_argument("--quiet", action="store_true")
    b.add_argument("overrides", nargs="*", help="key=value config overrides")
    b.set_defaults(func=_cmd_data_build)

    ps = sub.add_parser("plot-scene", help="draw a scenario sample: map, agents, ego history and future")
    ps.add_argument("--scenario", required=True)
    ps.add_argument("--index", type=count(0), default=0)
    ps.add_argument("--out", default="scene.png")
    ps.set_defaults(func=_cmd_plot_scene)

    sub.add_parser("train", help="train an AnchDrive model: hybridplan train --config CFG --data CACHE "
                   "(hybridplan train --help for all options)")

    pl = sub.add_parser("plan", help="plan one scenario sample and draw the Figure 2 view")
    pl.add_argument("--scenario", required=True)
    pl.add_argument("--index", type=count(0), default=0)
    pl.add_argument("--config", default=None, help="planner config YAML (default configs/planner.yaml)")
    pl.add_argument("--out", default="plan.png")
    pl.add_argument("overrides", nargs="*", help="key=value config overrides")
    pl.set_defaults(func=_cmd_plan)

    de = sub.add_parser("demo", help="plan a scene with the shipped model and write the figure")
    de.add_argument("--data", default=None, help="CommonRoad folder (default $HYBRIDPLAN_DATA or ../shared/data/commonroad)")
    de.add_argument("--scenario", default="USA_US101-22_1_T-1.xml")
    de.add_argument("--index", type=count(0), default=10)
    de.add_argument("--config", default=None)
    de.add_argument("--out", default="demo_plan.png")
    de.add_argument("overrides", nargs="*")
    de.set_defaults(func=_cmd_demo)

    be = sub.add_parser("bench", help="print the latency of each planner stage")
    be.add_argument("--data", default=None)
    be.add_argument("--scenes", type=count(1), default=50)
    be.add_argument("--config", default=None)
    be.set_defaults(func=_cmd_bench)

    ev = sub.add_parser("eval", help="EPDMS evaluation of planners (Table 1 layout)")
    from hybridplan.eval.cli import add_eval_arguments

    add_eval_arguments(ev)
    ev.set_defaults(func=_cmd_eval)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["train"]:  # its own parser (also used by torchrun): pass everything through
        from hybridplan.model.train import main as train_main

        return train_main(argv[1:])
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # usage error (2) or --help (0), already printed
        return exc.code if isinstance(exc.code, int) else 2
    try:
        return int(args.func(args) or 0)
    except _user_errors() as exc:
        print(f"hybridplan: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", signal.SIGINT)
        kept = f"; what was done is in {args.out} (run.json says interrupted)" if args.command == "eval" else ""
        print(f"hybridplan: interrupted by {signal.Signals(signum).name}{kept}", file=sys.stderr)
        return 128 + signum


if __name__ == "__main__":
    sys.exit(main())
