"""Command line: ``python -m mapexrl <command>``.

Commands:
    maps        list the maps found in the data folder and the fixed split
    draw        draw maps to PNG
    generate    write generated floor plans in MapEx format
    evaluate    run (method, map, start) episodes in parallel and build Table II
    train       train a policy (mapexrl, no_pred: SAC; motion_primitive: PPO; mapexrl_plus,
                no_pred_plus and their _lookahead forms: the successors), resuming from its last
                checkpoint when rerun
"""
from __future__ import annotations

import argparse
import re
import sys
import time
from dataclasses import replace
from pathlib import Path

from . import artifacts, evaluation, maps, registry, tables, viz
from .config import OPTIONS, REPO_ROOT, configure, option_default, resolve_data_dir
from .generator import generate_dataset
from .sources import maps_for


def _cmd_maps(args) -> int:
    root = resolve_data_dir(args.data)
    found = maps.available_maps(root)
    print(f"data folder: {root} ({len(found)} maps)")
    if not found:
        print(maps.missing_maps_message(root), file=sys.stderr)
        return 1
    split = {i: s for s in ("train", "test") for i in maps.split_ids(s)}
    for map_id in found:
        m = maps.load_map(map_id, root)
        print(f"  {map_id:16s} {split.get(map_id, '-'):5s} {m.paper_name or '':6s} "
              f"{m.size_m[0]:5.1f} x {m.size_m[1]:5.1f} m  {int(m.valid_space.max()):3d} rooms")
    return 0


def _cmd_draw(args) -> int:
    ms = maps.load_maps(args.maps if args.maps in ("train", "test", "all", "*") else
                        args.maps.split(","), args.data)
    out = viz.draw_maps(ms, args.out)
    print(f"wrote {out}")
    return 0


def _cmd_generate(args) -> int:
    folders = generate_dataset(args.out, args.n, seed=args.seed)
    print(f"wrote {len(folders)} floor plans to {args.out}")
    return 0


def _select_maps(spec: str, data_dir):
    """Split names ("train", "test", "all"), "*" (every map in the folder), or comma-separated
    ids. Returns the maps and whether they are the KTH test maps (the only maps the paper's
    numbers may stand beside)."""
    if spec in ("train", "test", "all"):
        ms = maps_for(spec, data_dir)
        return ms.maps, ms.kth and spec == "test"
    if spec == "*":
        ms = maps.load_maps("*", data_dir)
    else:
        ids = [s.strip() for s in spec.split(",") if s.strip()]
        if not ids:
            raise ValueError("--maps is empty: give train, test, all, * or comma-separated ids")
        ms = maps.load_maps(ids, data_dir)
    return ms, sorted(m.map_id for m in ms) == sorted(maps.split_ids("test"))


def default_out(predictor: str) -> Path:
    """Where ``evaluate`` writes without ``--out``: under ``work/`` (git-ignored), never over the
    committed ``results/``."""
    return REPO_ROOT / "work" / "evaluation" / re.sub(r"[^A-Za-z0-9_.-]+", "-", predictor)


def _check_evaluate_args(args, methods) -> None:
    """Every input error of ``evaluate`` as one ValueError line, before any episode runs."""
    if not methods:
        raise ValueError("--methods is empty; known: " + ", ".join(registry.METHODS))
    if args.jobs == 0 or args.jobs < -1:
        raise ValueError(f"--jobs must be a positive number of worker processes, or -1 for all "
                         f"cores; got {args.jobs}")
    for m in methods:
        registry.check_method(m)
    registry.parse_predictor(args.predictor)
    if args.policy_dir and not args.out:
        # episode files are keyed by method, map and start: other policies in the default folder
        # would be refused as another run
        raise ValueError("--policy-dir needs --out (a folder of its own for these episodes)")
    absent = {m: registry.missing_policy(m, args.policy_dir) for m in methods}
    absent = {m: p for m, p in absent.items() if p}
    if absent:
        raise ValueError("no trained policy: " + "; ".join(
            f"{p} (python -m mapexrl train {m})" for m, p in absent.items()))
    for m in methods:   # a rule or a user's planner that cannot be built fails here, not in a worker
        if m not in registry.TRAINED:
            registry.make_planner(m)


def _check_predictor(name: str, ms) -> None:
    """Load a learned predictor once for each map's weights, so that missing or broken weights
    are one line naming the file before the workers start."""
    if not registry.parse_predictor(name).learned:
        return
    seen = set()
    for m in ms:
        folder = registry.parse_predictor(name).weights_dir_for(m.map_id)
        if folder not in seen:
            seen.add(folder)
            registry.make_predictor(name, m)


def _cmd_evaluate(args) -> int:
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    _check_evaluate_args(args, methods)
    cfg = _config(args)
    ms, kth = _select_maps(args.maps, cfg.data_dir)
    _check_predictor(args.predictor, ms)
    out = Path(args.out) if args.out else default_out(args.predictor)
    df, wall = evaluation.run_protocol(methods, ms, out, args.predictor, cfg, kth=kth,
                                       policy_dir=args.policy_dir, n_jobs=args.jobs,
                                       backend=args.backend, replace=args.replace)
    where = "KTH test maps" if kth else (
        f"{len(ms)} map(s) from {resolve_data_dir(cfg.data_dir)}" if args.maps != "test"
        else f"{len(ms)} GENERATED maps (no KTH data)")
    title = f"{len(df)} episodes, predictor '{args.predictor}', {where}"
    paths = tables.build_table2(df, out, title, paper=kth)
    n_run = df.attrs.get("n_run", 0)
    command = "python -m mapexrl " + " ".join(sys.argv[1:] if argv_cache is None else argv_cache)
    if not evaluation.log_invocation(out / "command.txt", command, n_run, len(df), wall):
        print(f"all {len(df)} episodes were finished already: nothing run, "
              f"{out / 'command.txt'} kept")
    print(paths["md"].read_text())
    print(f"wall time {wall:.1f} s ({n_run} episode(s) run); results in {out}")
    return 0


def _add_options(p, names) -> None:
    """The run options (mapexrl.config.OPTIONS) as flags; their notebook parameters have the
    same names."""
    for name in names:
        p.add_argument("--" + name.replace("_", "-"), dest=name, type=int, default=None,
                       help=f"{OPTIONS[name][2]} (default {option_default(name)})")


def _config(args):
    """The run's Config from the option flags and --data."""
    return configure(data=args.data, **{k: getattr(args, k) for k in OPTIONS if hasattr(args, k)})


def _cmd_train_plus(args) -> int:
    """MapExRL+ / No-Pred+ (:mod:`mapexrl.rl.plus`): the quick profile is its smoke run."""
    from .rl import plus  # torch: only for this command
    if args.reward_scale is not None or args.generated_maps is not None or args.budget or args.top_n:
        raise ValueError("--reward-scale, --generated-maps, --budget and --top-n are options of the "
                         "paper's SAC; MapExRL+ takes its own (python -m mapexrl.rl.plus --help)")
    base, lookahead = args.variant.removesuffix("_lookahead"), args.variant.endswith("_lookahead")
    quick = args.profile == "quick"
    if quick and not args.out:
        raise ValueError("--profile quick needs --out: the default folder holds the committed "
                         f"policy ({artifacts.policy_path(args.variant).parent})")
    cfg = plus.PROFILES[{(True, False): "smoke", (False, False): "full",
                         (True, True): "smoke_lookahead", (False, True): "lookahead"}[quick, lookahead]]
    cfg = replace(cfg, seed=args.train_seed, **({"threads": args.threads} if args.threads else {}))
    out = args.out or (artifacts.policy_path(args.variant).parent if lookahead else None)
    t = time.perf_counter()
    path = plus.train_plus(base, out, cfg, data_dir=args.data)
    print(f"{args.variant}: {path} ({time.perf_counter() - t:.1f} s in this run)")
    return 0


def _cmd_train(args) -> int:
    if args.variant in PLUS_VARIANTS:
        return _cmd_train_plus(args)
    from .rl import training  # torch and SB3: only for this command
    algo = "ppo" if args.variant == "motion_primitive" else "sac"
    extra = {k: v for k, v in (("threads", args.threads), ("reward_scale", args.reward_scale),
                                 ("generated_maps", args.generated_maps)) if v is not None}
    if algo == "ppo" and {"reward_scale", "generated_maps"} & set(extra):
        raise ValueError("--reward-scale and --generated-maps are SAC options")
    if algo == "sac" and not args.out and {"reward_scale", "generated_maps"} & set(extra):
        raise ValueError("an experiment (--reward-scale, --generated-maps) needs --out: the "
                         "default folder holds the paper-profile policy")
    env_cfg = _config(args)
    if not args.out and env_cfg != configure(data=args.data):
        raise ValueError("--budget / --top-n other than the paper's need --out: the default "
                         "folder holds the paper-profile policy")
    cfg = replace(training.PROFILES[algo][args.profile], seed=args.train_seed, **extra)
    out = Path(args.out) if args.out else None
    t = time.perf_counter()
    if algo == "sac":
        path = training.train_sac(out, variant=args.variant, cfg=cfg, data_dir=env_cfg.data_dir,
                                  env_cfg=env_cfg)
    else:
        path = training.train_ppo(out, cfg=cfg, data_dir=env_cfg.data_dir, env_cfg=env_cfg)
    print(f"{args.variant}: {path} ({time.perf_counter() - t:.1f} s in this run)")
    return 0


argv_cache = None
#: the successor policies (:mod:`mapexrl.rl.plus`, trained by ``train`` too)
PLUS_VARIANTS = ("mapexrl_plus", "no_pred_plus", "mapexrl_plus_lookahead", "no_pred_plus_lookahead")


def main(argv=None) -> int:
    global argv_cache
    argv_cache = argv
    ap = argparse.ArgumentParser(prog="python -m mapexrl", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("maps", help="list maps and the split")
    p.add_argument("--data", help="folder of maps in MapEx format")
    p.set_defaults(fn=_cmd_maps)
    p = sub.add_parser("draw", help="draw maps to a PNG")
    p.add_argument("--maps", default="test", help="train, test, all, * or comma-separated ids")
    p.add_argument("--data", help="folder of maps in MapEx format")
    p.add_argument("--out", default=str(REPO_ROOT / "figures" / "maps.png"))
    p.set_defaults(fn=_cmd_draw)
    p = sub.add_parser("generate", help="write generated floor plans (MapEx format)")
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("-n", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(fn=_cmd_generate)
    p = sub.add_parser("evaluate", help="run episodes and build Table II")
    p.add_argument("--methods", default="nearest,random",
                   help="comma-separated method names: " + ", ".join(registry.METHODS)
                   + ", or package.module:ClassName for a planner of your own")
    p.add_argument("--maps", default="test", help="train, test, all, * or comma-separated ids")
    p.add_argument("--data", help="folder of maps in MapEx format (a user's own buildings)")
    p.add_argument("--predictor", default="ensemble",
                   help="predictor used by the planners and for the IoU (default: the learned "
                   "ensemble; 'observed' for the observed map only): " + ", ".join(registry.PREDICTORS)
                   + ", ensemble:DIR or package.module:ClassName")
    _add_options(p, ("starts", "seed", "budget", "top_n"))
    p.add_argument("--out", help="output folder (default work/evaluation/<predictor>; the "
                                 "committed results/ change only through the pipeline or --out)")
    p.add_argument("--replace", action="store_true",
                   help="run again the finished episodes in --out that another run produced "
                        "(another predictor, seed, budget, policy or library); without it such a "
                        "folder is refused")
    p.add_argument("--policy-dir", help="folder of trained policies (<dir>/<variant>/policy.pt) to "
                                        "use instead of the committed weights/policies")
    p.add_argument("--jobs", type=int, default=-1, help="worker processes (-1 = all cores)")
    p.add_argument("--backend", default="loky", choices=("loky", "ray"),
                   help="joblib backend; 'ray' runs the jobs on a Ray cluster")
    p.set_defaults(fn=_cmd_evaluate)
    p = sub.add_parser("train", help="train a policy (resumes from its last checkpoint)")
    p.add_argument("variant", choices=("mapexrl", "no_pred", "motion_primitive") + PLUS_VARIANTS)
    p.add_argument("--profile", choices=("quick", "paper"), default="paper")
    p.add_argument("--seed", dest="train_seed", type=int, default=0,
                   help="seed of SAC / PPO and of the environment (not an evaluation option)")
    _add_options(p, ("budget", "top_n"))
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: the profile's)")
    p.add_argument("--out", help="run folder (default weights/policies/<variant>)")
    p.add_argument("--data", help="folder of maps in MapEx format")
    p.add_argument("--reward-scale", type=float, help="SAC: learn from reward x this (paper: 1)")
    p.add_argument("--generated-maps", type=int,
                   help="SAC: add this many generated floor plans to the training maps (paper: 0)")
    p.set_defaults(fn=_cmd_train)
    args = ap.parse_args(argv)
    try:
        return args.fn(args)
    except (maps.MapFormatError, maps.MapsNotFoundError, ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
