"""The wall threshold of an ensemble: the probability at which its mean map is binarised for the
IoU of SPEC section 5, chosen on validation maps that are never test maps.

A network trained with a wall-weighted loss outputs probabilities whose best cut for this metric
(which forgives a predicted wall within 50 cm of a true one) need not be 0.5, and in a building it
never saw it is less sure of walls than in the floors it trained on. So the threshold is chosen
in the condition that the predictor must serve in a new building (on the test maps, whose
buildings' other floors it trained on, 0.5 scored about 0.01 IoU better: ``docs/deviations.md``):

* **Validation set** (default ``--maps train``): the snapshots of the quality protocol
  (:func:`.quality.test_snapshots`: Nearest and Random episodes, 3 starts, the observed map at
  20 / 40 / 60 / 80 % coverage) of the nine KTH *training* maps, each predicted by the
  building-held-out twin of the ensemble (``--held-out-root``), which never saw a floor of its
  building. ``--maps generated:A-B`` scores the ensemble itself on generated plans instead.
* **Choice**: on the grid 0.10, 0.15, ..., 0.70, the threshold with the highest mean over the
  four coverage levels of the mean IoU at that level (ties: the one nearest 0.5).
* **Rule** (``--rule``, :mod:`mapexrl.walls`): ``threshold`` (the mean cut at the threshold) or
  ``ridge`` (the cut kept on the ridges of the mean, on a grid from 0.05); the sweep of another
  rule than ``threshold`` is written beside, with the suffix ``_<rule>``, and ``--write``
  records the rule as ``wall_rule`` beside the threshold.

``python -m mapexrl.prediction.calibrate [--weights W] [--held-out-root R] [--maps M] [--write]``
prints the sweep, writes it to ``<results>/wall_threshold.{csv,md}`` and a figure, and with
``--write`` records the choice as ``wall_threshold`` in the manifests of ``W`` and of its
held-out twins (:class:`.ensemble.EnsemblePredictor` reads it; the simulator's IoU and every
quality table use it).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import pandas as pd

from ..artifacts import PREDICTOR_WEIGHTS
from ..config import REPO_ROOT
from ..maps import Map
from ..metrics import IoUMetric
from ..planning_value import parse_maps
from ..predictors import Predictor
from ..progress import tqdm
from ..registry import ensemble
from ..registry import held_out_factory as registry_held_out
from ..starts import load_eval_starts
from .quality import LEVELS, test_snapshots
from ..walls import WALL_RULES, check_rule, predicted_walls

#: the thresholds tried (from 0.10: the building-scale predictor, trained with a committing loss,
#: puts its best cut near 0.2, the edge of the first grid)
GRID = tuple(np.round(np.arange(0.10, 0.7001, 0.05), 2))
#: the grid of the ridge rule, whose best cut lies lower (a thin line costs few false walls)
RIDGE_GRID = tuple(np.round(np.arange(0.05, 0.5001, 0.05), 2))


def sweep(maps_: Sequence[Map], predictor_for: Callable[[Map], Predictor],
          thresholds: Sequence[float] = GRID, n_starts: int = 3, levels=LEVELS,
          progress: bool = True, rule: str = "threshold") -> pd.DataFrame:
    """One row per (snapshot, threshold): the IoU of ``predictor_for(map)``'s mean binarised at
    the threshold under the wall ``rule`` (:func:`.walls.predicted_walls`)."""
    check_rule(rule)
    starts = load_eval_starts(maps_, n=n_starts)
    snaps = test_snapshots(maps_, starts, n_starts=n_starts, levels=levels, progress=progress)
    by_id = {m.map_id: m for m in maps_}
    metrics, predictors, rows = {}, {}, []
    for k, s in enumerate(tqdm(snaps, desc="wall threshold: snapshots", disable=not progress,
                               unit="snapshot")):
        m = by_id[s["map"]]
        if m.map_id not in metrics:
            metrics[m.map_id] = IoUMetric(m.ground_truth, m.valid_space)
            predictors[m.map_id] = predictor_for(m)
        mean, _ = predictors[m.map_id].predict(s["observed"])
        for t in thresholds:
            rows.append({"map": m.map_id, "snapshot": k, "level": s["level"], "threshold": float(t),
                         "iou": metrics[m.map_id](predicted_walls(mean, t, rule),
                                                  s["observed"])})
    return pd.DataFrame(rows)


def table(df: pd.DataFrame) -> pd.DataFrame:
    """Mean IoU per threshold (rows) and coverage level (columns), and their mean (``mean``)."""
    if df.empty:
        raise ValueError("no snapshots to choose a wall threshold on")
    out = df.pivot_table(index="threshold", columns="level", values="iou", aggfunc="mean")
    out["mean"] = out.mean(axis=1)
    return out


def choose(df: pd.DataFrame) -> float:
    """The threshold of the module docstring's rule."""
    t = table(df)["mean"]
    best = t.max()
    ties = [float(x) for x in t.index[np.isclose(t.values, best, rtol=0, atol=1e-12)]]
    return min(ties, key=lambda x: (round(abs(x - 0.5), 9), x))


def manifests(weights: Path, held_out_root: Path | None) -> list[Path]:
    """The manifests a ``--write`` updates: the ensemble's and its held-out twins'."""
    out = [Path(weights) / "manifest.json"]
    if held_out_root is not None and Path(held_out_root).is_dir():
        out += sorted(p for p in Path(held_out_root).glob("*/manifest.json"))
    return out


def write_threshold(paths: Sequence[Path], threshold: float, source: dict,
                    rule: str = "threshold") -> None:
    """Record ``wall_threshold``, ``wall_rule`` (and where they came from) in each manifest;
    ``plain_wall_threshold`` is the threshold of the plain rule (this one, or the one the
    manifest had when a thinning rule replaces it)."""
    check_rule(rule)
    if not 0.0 < threshold < 1.0:
        raise ValueError(f"wall threshold {threshold}: expected a probability in (0, 1)")
    missing = [p for p in paths if not p.exists()]
    if missing:
        raise FileNotFoundError(f"{missing[0]}: no manifest to record the wall threshold in")
    manifests = [json.loads(p.read_text()) for p in paths]
    if rule != "threshold":
        # a rule that thins the walls: the plain cut stays for the uses that need solid walls
        # (Predictor.plain_cut): each manifest's own, else the main's (the first path)
        plains = [plain_cut_of(m) for m in manifests]
        if plains[0] is None:
            raise ValueError(f"{paths[0]}: no plain cut recorded to keep beside the {rule!r} rule; "
                             f"calibrate the plain rule first (--rule threshold --write)")
    for i, (p, manifest) in enumerate(zip(paths, manifests)):
        manifest["plain_wall_threshold"] = (float(threshold) if rule == "threshold"
                                            else plains[i] if plains[i] is not None else plains[0])
        manifest["wall_threshold"] = float(threshold)
        manifest["wall_rule"] = rule
        manifest["wall_threshold_source"] = source
        p.write_text(json.dumps(manifest, indent=1))


def plain_cut_of(manifest: dict) -> float | None:
    """The plain cut a manifest records: ``plain_wall_threshold``, else its ``wall_threshold``
    when its rule is the plain one; None when it has neither."""
    if "plain_wall_threshold" in manifest:
        return float(manifest["plain_wall_threshold"])
    if manifest.get("wall_rule", "threshold") == "threshold" and "wall_threshold" in manifest:
        return float(manifest["wall_threshold"])
    return None


def held_out_factory(root: Path) -> Callable[[Map], Predictor]:
    """``map -> the twin in root that never saw the map's building``; SystemExit naming the
    folder when the building has none."""
    make = registry_held_out(root)

    def checked(m: Map) -> Predictor:
        try:
            return make(m)
        except (FileNotFoundError, ValueError) as err:
            raise SystemExit(f"{err} (or choose on --maps generated:A-B)") from None
    return checked


def markdown(df: pd.DataFrame, chosen: float, what: str, command: str) -> str:
    t = table(df)
    cols = [c for c in t.columns if c != "mean"]
    n = df.drop_duplicates("snapshot").groupby("level").size()
    md = ["# Wall threshold of the predictor", "",
          f"Mean IoU (SPEC section 5) of {what}, the mean binarised at each threshold; "
          f"snapshots per coverage level: {', '.join(f'{lv:g}: {n.get(lv, 0)}' for lv in cols)}. "
          f"Chosen: the highest mean over the levels (`mapexrl.prediction.calibrate`).", "",
          "| threshold | " + " | ".join(f"IoU at {lv:g}" for lv in cols) + " | mean |",
          "|---" * (len(cols) + 2) + "|"]
    for thr, row in t.iterrows():
        mark = "**" if np.isclose(thr, chosen) else ""
        md.append(f"| {mark}{thr:.2f}{mark} | " + " | ".join(f"{row[c]:.3f}" for c in cols)
                  + f" | {mark}{row['mean']:.3f}{mark} |")
    md += ["", f"Chosen wall threshold: **{chosen:.2f}**.", "", f"Command: `{command}`", ""]
    return "\n".join(md)


def figure(df: pd.DataFrame, chosen: float, path: Path, title: str) -> None:
    """IoU against the threshold, one line per coverage level and their mean."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t = table(df)
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    for c in t.columns:
        style = dict(color="k", lw=2.2) if c == "mean" else dict(lw=1.4)
        ax.plot(t.index, t[c], marker="o", ms=3,
                label="mean of the levels" if c == "mean" else f"coverage {c:g}", **style)
    ax.axvline(chosen, color="tab:red", ls="--", lw=1.2, label=f"chosen {chosen:.2f}")
    ax.axvline(0.5, color="grey", ls=":", lw=1.0)
    ax.set_xlabel("wall threshold (mean probability)")
    ax.set_ylabel("IoU")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.16))
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _relative(p: Path) -> Path:
    """``p`` relative to the repository where it lies inside it (for the records), as the
    evaluation records its paths."""
    p = Path(p).resolve()
    return p.relative_to(REPO_ROOT) if p.is_relative_to(REPO_ROOT) else p


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mapexrl.prediction.calibrate",
                                 description="Choose an ensemble's wall threshold on validation maps.")
    ap.add_argument("--weights", default=str(PREDICTOR_WEIGHTS), help="the ensemble")
    ap.add_argument("--held-out-root", default=None,
                    help="its building-held-out twins (default: weights/predictor_held_out for "
                         "the default ensemble, else <weights>_held_out)")
    ap.add_argument("--maps", default="train",
                    help="train (default: the KTH training maps, each predicted by its held-out "
                         "twin) or generated:A-B (the ensemble itself on generated plans)")
    ap.add_argument("--results", default=None,
                    help="folder for wall_threshold.{csv,md,png} (default results/predictor, "
                         "or results/<weights name> for another ensemble)")
    ap.add_argument("--starts", type=int, default=3, help="starts per map")
    ap.add_argument("--rule", default="threshold", choices=WALL_RULES,
                    help="how the mean becomes walls (mapexrl.walls; default threshold, the "
                         "plain cut); --write records it as wall_rule")
    ap.add_argument("--write", action="store_true",
                    help="record the choice in the manifests of the ensemble and its twins")
    args = ap.parse_args(argv)
    weights = Path(args.weights)
    if not (weights / "manifest.json").exists():
        raise SystemExit(f"{weights / 'manifest.json'}: no ensemble here")
    default = weights.resolve() == Path(PREDICTOR_WEIGHTS).resolve()
    root = Path(args.held_out_root) if args.held_out_root else (
        weights.parent / "predictor_held_out" if default else weights.parent / f"{weights.name}_held_out")
    root = _relative(root)
    if args.maps == "train":
        factory = held_out_factory(root)
        what = f"the KTH training maps, each predicted by its building-held-out twin ({root})"
        title = "Wall threshold on validation: KTH training maps, building-held-out twins"
    else:
        main_ensemble = ensemble(weights)
        factory, what = (lambda m: main_ensemble), f"{_relative(weights)} on the plans {args.maps}"
        title = f"Wall threshold on validation: {_relative(weights)}, plans {args.maps}"
    maps_ = parse_maps(args.maps)
    grid = GRID if args.rule == "threshold" else RIDGE_GRID
    df = sweep(maps_, factory, thresholds=grid, n_starts=args.starts, rule=args.rule)
    chosen = choose(df)
    results = Path(args.results) if args.results else (
        Path("results/predictor") if default else Path("results") / weights.name)
    results.mkdir(parents=True, exist_ok=True)
    suffix = ("" if args.maps == "train" else "_" + args.maps.replace(":", "_")) + \
        ("" if args.rule == "threshold" else f"_{args.rule}")
    command = "python -m mapexrl.prediction.calibrate " + " ".join(sys.argv[1:] if argv is None else argv)
    df.to_csv(results / f"wall_threshold{suffix}.csv", index=False)
    if args.rule != "threshold":
        what += f", walls by the `{args.rule}` rule (`mapexrl.walls`)"
        title += f", {args.rule} rule"
    text = markdown(df, chosen, what, command)
    (results / f"wall_threshold{suffix}.md").write_text(text)
    fig_path = (Path("figures/predictor_wall_threshold.png") if default and not suffix
                else results / f"wall_threshold{suffix}.png")
    figure(df, chosen, fig_path, title)
    print(text)
    if args.write:
        paths = manifests(weights, root if args.maps == "train" or root.is_dir() else None)
        write_threshold(paths, chosen, {"command": command, "maps": args.maps,
                                        "table": str(results / f"wall_threshold{suffix}.md")},
                        rule=args.rule)
        print(f"wall_threshold {chosen:.2f} ({args.rule}) written to {len(paths)} manifest(s): "
              + ", ".join(str(p) for p in paths))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
