"""Leakage check: the main ensemble versus an ensemble that never saw a floor of the building.

``python -m mapexrl.prediction.held_out --building 50052748 [--train]`` scores both on the test
maps of that building (the quality protocol of :mod:`.quality`) and writes
``results/predictor/held_out_<building>.{csv,md}`` with the command beside them. ``--train``
first trains (or resumes) the held-out ensemble into ``weights/predictor_held_out/<building>``
with the main ensemble's recipe (:func:`train_held_out`); ``--weights`` / ``--held-out-root`` /
``--results`` point at another main ensemble, its held-out ones and their results folder.

``python -m mapexrl.prediction.held_out --summary`` gathers what the four buildings wrote into
``results/predictor/held_out.{md,csv}``: the quality bars of both ensembles over all test maps,
side by side, and the MapEx row of Table II with the main ensemble and with the building-held-out
ones (``python -m mapexrl evaluate --methods mapex --maps test --predictor ensemble_held_out``).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import fields, replace
from pathlib import Path

import pandas as pd

from ..artifacts import HELD_OUT_ROOT, PREDICTOR_WEIGHTS
from ..config import REPO_ROOT
from ..maps import building_of, split_ids
from ..sources import maps_for
from ..starts import load_eval_starts
from ..tables import COMBINED, df_to_markdown, map_label, mean_ci, summarise
from .ensemble import EnsemblePredictor, train_ensemble
from .finetune import MEMBERS, finetune_ensemble
from .model import network_from_config
from .train import PROFILES as TRAIN_PROFILES, TrainConfig
from .figures import quality_curves
from .quality import evaluate_quality, quality_table, test_snapshots

__all__ = ["HELD_OUT_ROOT", "main", "summary", "test_buildings"]


def test_buildings() -> list[str]:
    """The buildings of the test maps, in map order."""
    return list(dict.fromkeys(building_of(m) for m in split_ids("test")))


def summary(results=REPO_ROOT / "results", quality_dir=None) -> str:
    """The leakage report over every test building (see the module docstring); returns its
    markdown and writes ``held_out.{md,csv}`` beside the per-building files, which are read from
    ``quality_dir`` (default ``results/predictor``). The MapEx rows of Table II (``results/
    evaluation``) are the committed ensemble's, so they are added only for the default folder."""
    out = Path(results) / "predictor" if quality_dir is None else Path(quality_dir)
    with_table2 = out.resolve() == (Path(results) / "predictor").resolve()
    missing = [b for b in test_buildings() if not (out / f"held_out_{b}.csv").exists()]
    if missing:
        raise FileNotFoundError(
            f"{out}: no held-out quality for building(s) {', '.join(missing)}; run "
            + "; ".join(f"python -m mapexrl.prediction.held_out --building {b} --train" for b in missing))
    q = pd.concat([pd.read_csv(out / f"held_out_{b}.csv") for b in test_buildings()])
    q.to_csv(out / "held_out.csv", index=False)
    table = quality_table(q)
    table = table[[c for c in ("observed", "thicken", "ensemble", "ensemble_held_out",
                               "ensemble - observed", "ensemble_held_out - observed",
                               "ensemble - thicken", "ensemble_held_out - thicken",
                               "ensemble AUROC", "ensemble_held_out AUROC", "ensemble AUROC (50 cm)",
                               "ensemble_held_out AUROC (50 cm)") if c in table]]
    md = [f"# Leakage check: the main ensemble versus building-held-out ensembles\n",
          f"Prediction IoU on the {q['map'].nunique()} test maps "
          f"({q.groupby(['map', 'start_index', 'planner', 'level']).ngroups} snapshots); "
          "`ensemble_held_out` is, for each test map, the ensemble trained without any floor of "
          "its building.\n", df_to_markdown(table), ""]
    rows = []
    for predictor in ("ensemble", "ensemble_held_out"):
        f = Path(results) / "evaluation" / predictor / "episodes.csv"
        if with_table2 and f.exists():
            df = pd.read_csv(f)
            df = df[(df["method"] == "mapex") & df["map"].isin(split_ids("test"))]
            rows.append(df.assign(method=f"mapex ({predictor})"))
    if len(rows) == 2 and all(len(r) for r in rows):
        n = "/".join(str(len(r)) for r in rows)
        s = summarise(pd.concat(rows))
        s = s[s["metric"] == "reward"].pivot_table(index="method", columns="map", values="mean",
                                                    sort=False)
        md += [f"## MapEx in Table II with each predictor (mean reward, {n} test episodes)\n",
               df_to_markdown(s, digits=1), ""]
        key = ["map", "start_index"]
        pair = rows[1].merge(rows[0], on=key, suffixes=("_held_out", "_main"))
        pair["diff"] = pair["reward_held_out"] - pair["reward_main"]
        cells = {}
        groups = sorted((map_label(m), g) for m, g in pair.groupby("map"))
        for label, g in groups + [(COMBINED, pair)]:
            mean, half, k = mean_ci(g["diff"])
            cells[label] = f"{mean:+.1f} ± {half:.1f} ({k})"
        md += ["Paired by start (held-out minus main ensemble; mean ± 95 % CI, episodes):\n",
               df_to_markdown(pd.DataFrame([cells], index=["MapEx reward difference"])), ""]
    elif with_table2:
        md += ["MapEx with the held-out ensembles: not evaluated yet (`python -m mapexrl evaluate "
               "--methods mapex --maps test --predictor ensemble_held_out`).", ""]
    text = "\n".join(md)
    (out / "held_out.md").write_text(text)
    return text


def train_held_out(main_weights: Path, out: Path, building: str, profile: str = "paper",
                   maps_=None, threads: int | None = None) -> Path:
    """Train (or resume) the ensemble without ``building`` with the main ensemble's recipe: the
    compact U-Net's three members with the training config its manifest records (loss
    weighting, steps, crop...), or for the building-scale predictor (``arch`` ``ffc_unet``)
    one member fine-tuned from the shared pretrained trunk (it never saw a KTH map).
    ``maps_``: the training maps (default: the KTH training split); ``threads``: torch threads
    (default: the recipe's)."""
    manifest = json.loads((Path(main_weights) / "manifest.json").read_text())
    cuts = wall_cuts(manifest)
    if manifest.get("arch") == "ffc_unet":
        trunk = Path(main_weights) / "trunk"
        done = finetune_ensemble(maps_ if maps_ is not None else maps_for("train").maps, out,
                                 trunk, profile, building, MEMBERS[:1], progress=False)
        if done is None:
            raise RuntimeError(f"{out}: fine-tuning stopped early; rerun to continue")
        twin = json.loads((Path(done) / "manifest.json").read_text())
        (Path(done) / "manifest.json").write_text(json.dumps({**twin, **cuts}, indent=1))
        return done
    train_cfg = recipe_of(manifest, profile)
    if threads is not None:
        train_cfg = replace(train_cfg, threads=threads)
    return train_ensemble(out, profile=profile, seed=manifest.get("seed", 0),
                          held_out_building=building, train_cfg=train_cfg,
                          model_cfg=network_from_config(manifest["model"]).cfg,
                          **cuts)


def wall_cuts(manifest: dict) -> dict:
    """The wall cut a twin takes from its main ensemble's manifest: ``wall_threshold``,
    ``wall_rule`` and ``plain_wall_threshold`` (where none is recorded, the threshold: what
    ``Predictor.plain_cut`` reads for the main)."""
    threshold = float(manifest.get("wall_threshold", 0.5))
    return {"wall_threshold": threshold, "wall_rule": str(manifest.get("wall_rule", "threshold")),
            "plain_wall_threshold": float(manifest.get("plain_wall_threshold", threshold))}


def recipe_of(manifest: dict, profile: str = "paper") -> TrainConfig:
    """The members' training config recorded in a compact ensemble's manifest (the profile's
    default where an older manifest has none); its ``seed`` is the ensemble's base seed, which
    :func:`.ensemble.train_ensemble` turns into one seed per member."""
    if "train" not in manifest:
        return TRAIN_PROFILES[profile]
    known = {f.name for f in fields(TrainConfig)}
    return TrainConfig(**{k: v for k, v in manifest["train"].items() if k in known})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mapexrl.prediction.held_out", description=__doc__)
    ap.add_argument("--summary", action="store_true",
                    help="gather every building's results (in --results) into held_out.md there")
    ap.add_argument("--building", help="building id (see mapexrl/data/splits.json)")
    ap.add_argument("--train", action="store_true", help="train/resume the held-out ensemble first")
    ap.add_argument("--starts", type=int, default=3, help="fixed starts per test map")
    ap.add_argument("--weights", default=str(PREDICTOR_WEIGHTS),
                    help="the main ensemble (default weights/predictor)")
    ap.add_argument("--held-out-root", default=str(HELD_OUT_ROOT),
                    help="folder of the held-out ensembles, one sub-folder per building")
    ap.add_argument("--results", default=str(REPO_ROOT / "results" / "predictor"),
                    help="folder for held_out_<building>.{csv,md}")
    ap.add_argument("--threads", type=int, default=None,
                    help="torch threads for --train (default: the main ensemble's recipe)")
    args = ap.parse_args(argv)
    if args.summary:
        try:
            print(summary(quality_dir=Path(args.results)))
        except FileNotFoundError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        return 0
    if not args.building:
        ap.error("give --building B (one of " + ", ".join(test_buildings()) + ") or --summary")
    main_weights, weights = Path(args.weights), Path(args.held_out_root) / args.building
    if args.train:
        train_held_out(main_weights, weights, args.building, threads=args.threads)
    test = [m for m in maps_for("test").maps if building_of(m.map_id) == args.building]
    if not test:
        print(f"error: no test map in building {args.building}", file=sys.stderr)
        return 2
    t = time.perf_counter()
    snaps = test_snapshots(test, load_eval_starts(test), n_starts=args.starts)
    q = evaluate_quality(test, snaps, {"ensemble": EnsemblePredictor(main_weights),
                                       "ensemble_held_out": EnsemblePredictor(weights)})
    out = Path(args.results)
    out.mkdir(parents=True, exist_ok=True)
    q.to_csv(out / f"held_out_{args.building}.csv", index=False)
    table = quality_table(q)
    (out / f"held_out_{args.building}.md").write_text(
        f"Test maps {', '.join(m.paper_name or m.map_id for m in test)} (building {args.building}), "
        f"{len(snaps)} snapshots\n\n" + df_to_markdown(table) + "\n")
    (out / f"held_out_{args.building}.command.txt").write_text(
        "python -m mapexrl.prediction.held_out " + " ".join(argv if argv is not None else sys.argv[1:])
        + f"\nwall time {time.perf_counter() - t:.1f} s\n")
    # the main ensemble's figure goes to figures/; another ensemble's beside its results
    default_results = Path(args.results).resolve() == (REPO_ROOT / "results" / "predictor").resolve()
    quality_curves(q, (REPO_ROOT / "figures" / f"predictor_held_out_{args.building}.png")
                   if default_results else out / f"held_out_{args.building}.png")
    print(df_to_markdown(table))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
