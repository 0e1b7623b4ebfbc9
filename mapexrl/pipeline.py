"""The main job: run the notebooks in order with papermill (``./reproduce.sh`` calls this).

A stage whose outputs exist and whose inputs (the notebook, its parameters, the library source
and the files it names) are unchanged since its last successful run is skipped;
``--from-scratch`` reruns everything. Executed notebooks go to ``results/notebooks/``.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from .config import REPO_ROOT, resolve_data_dir
from .maps import available_maps, split_ids


@dataclass(frozen=True)
class Stage:
    name: str
    notebook: str
    """Path relative to the repository root."""
    outputs: tuple[str, ...]
    """Files (relative to the root) the stage must leave behind; ``{suffix}`` is ``_quick``
    under the quick profile and empty otherwise, ``{weights}`` the profile's weights root."""
    inputs: tuple[str, ...] = field(default_factory=tuple)
    """Extra files or folders whose content the stage depends on (the library is implied)."""


STAGES: tuple[Stage, ...] = (
    Stage("00_maps", "notebooks/00_maps.ipynb",
          outputs=("figures/test_maps.png", "figures/all_maps.png", "figures/generated_gallery.png",
                   "results/maps.csv")),
    Stage("01_train_predictor", "notebooks/01_train_predictor.ipynb",
          outputs=("{weights}/predictor/manifest.json", "figures/predictor_quality{suffix}.png",
                   "figures/predictor_loss{suffix}.png", "figures/predictor_gallery{suffix}.png",
                   "results/predictor/quality{suffix}.csv")),
)


def stage_outputs(stage: Stage, profile: str) -> list[str]:
    suffix = "_quick" if profile == "quick" else ""
    weights = "work/quick" if profile == "quick" else "weights"
    return [o.format(suffix=suffix, weights=weights) for o in stage.outputs]


def _hash_paths(paths: list[Path]) -> str:
    h = hashlib.sha256()
    for p in paths:
        files = sorted(q for q in p.rglob("*") if q.is_file()) if p.is_dir() else [p]
        for f in files:
            if f.suffix in (".pyc",) or "__pycache__" in f.parts:
                continue
            h.update(str(f.relative_to(REPO_ROOT) if f.is_relative_to(REPO_ROOT) else f).encode())
            h.update(f.read_bytes() if f.exists() else b"<missing>")
    return h.hexdigest()


def stage_stamp(stage: Stage, params: dict) -> str:
    paths = [REPO_ROOT / stage.notebook, REPO_ROOT / "mapexrl"] + [REPO_ROOT / p for p in stage.inputs]
    return hashlib.sha256((_hash_paths(paths) + json.dumps(params, sort_keys=True)).encode()).hexdigest()


def data_banner(data_dir: str | None) -> bool:
    """Print where the maps come from; True when the KTH test maps are present."""
    root = resolve_data_dir(data_dir)
    have = set(available_maps(root))
    kth = set(split_ids("all")) <= have
    if kth:
        print(f"[data] KTH floor plans from {root}")
    else:
        bar = "!" * 78
        print(f"{bar}\n!! No KTH maps in {root}.\n!! The pipeline runs on GENERATED floor plans: "
              f"its tables are not comparable to the paper.\n!! Point MAPEXRL_DATA at the "
              f"kth_test_maps/ folder of a MapEx clone for the real data.\n{bar}")
    return kth


def run(profile: str = "paper", from_scratch: bool = False, data_dir: str | None = None,
        stages: tuple[Stage, ...] = STAGES, out_dir: Path | None = None) -> int:
    import papermill as pm

    out_dir = Path(out_dir or REPO_ROOT / "results" / "notebooks")
    out_dir.mkdir(parents=True, exist_ok=True)
    kth = data_banner(data_dir)
    params = {"profile": profile, "data_dir": data_dir, "kth": kth}
    total = time.perf_counter()
    timings = []
    for stage in stages:
        suffix = "_quick" if profile == "quick" else ""
        stamp_file = out_dir / f"{stage.name}{suffix}.stamp"
        stamp = stage_stamp(stage, params)
        outputs = stage_outputs(stage, profile)
        done = all((REPO_ROOT / o).exists() for o in outputs)
        if not from_scratch and done and stamp_file.exists() and stamp_file.read_text() == stamp:
            print(f"[{stage.name}] up to date, skipped")
            timings.append((stage.name, "skipped"))
            continue
        print(f"[{stage.name}] running {stage.notebook} (profile {profile})", flush=True)
        t = time.perf_counter()
        executed = out_dir / f"{Path(stage.notebook).stem}{suffix}.ipynb"
        try:
            pm.execute_notebook(str(REPO_ROOT / stage.notebook), str(executed),
                                parameters={"profile": profile, "data_dir": data_dir,
                                            **({"from_scratch": True} if from_scratch else {})},
                                cwd=str(REPO_ROOT / "notebooks"), progress_bar=False,
                                kernel_name="python3")
        except Exception as exc:  # papermill wraps the cell's error; say where to look
            print(f"\n[{stage.name}] FAILED after {time.perf_counter() - t:.1f} s: "
                  f"{type(exc).__name__}: {str(exc).strip().splitlines()[-1] if str(exc).strip() else ''}\n"
                  f"  the executed notebook with the failing cell is {executed}", file=sys.stderr)
            return 1
        missing = [o for o in outputs if not (REPO_ROOT / o).exists()]
        if missing:
            print(f"[{stage.name}] FAILED: finished without writing {', '.join(missing)}",
                  file=sys.stderr)
            return 1
        stamp_file.write_text(stamp)
        dt = time.perf_counter() - t
        timings.append((stage.name, f"{dt:.1f} s"))
        print(f"[{stage.name}] done in {dt:.1f} s")
    print("\nstage timings: " + ", ".join(f"{n} {t}" for n, t in timings)
          + f"; total {time.perf_counter() - total:.1f} s")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mapexrl.pipeline", description=__doc__)
    ap.add_argument("--profile", choices=("quick", "paper"), default="paper")
    ap.add_argument("--from-scratch", action="store_true", help="rerun every stage")
    ap.add_argument("--data", default=None, help="folder of maps in MapEx format")
    args = ap.parse_args(argv)
    return run(args.profile, args.from_scratch, args.data)


if __name__ == "__main__":
    raise SystemExit(main())
