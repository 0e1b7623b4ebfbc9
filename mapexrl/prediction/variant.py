"""A variant of the compact ensemble's recipe, trained from the command line.

    python -m mapexrl.prediction.variant --out weights/predictor_unweighted --pos-weight 1 \
        [--members 1,2] [--threads 1]

trains the three members of stage 01's recipe (same snapshots, maps, steps and seeds) with the
changes given (``--pos-weight``, ``--steps``, ``--crop``) into ``--out``, in the format of
:class:`.ensemble.EnsemblePredictor` (so the result is the predictor ``ensemble:OUT``). Resumable:
finished members are kept and a member in progress resumes from its checkpoint. ``--members``
trains only those members and writes no manifest, so that members can train in parallel
processes; a last call without it finds them finished and writes the manifest. Its
building-held-out twins: ``python -m mapexrl.prediction.held_out --weights OUT --held-out-root
OUT_held_out --building B --train`` (they take the recipe from the manifest).
"""
from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from .ensemble import train_ensemble
from .train import PROFILES, TrainConfig


def variant_config(pos_weight: float | None = None, steps: int | None = None,
                   crop: int | None = None, threads: int | None = None) -> TrainConfig:
    """Stage 01's paper-profile training config with the given fields changed."""
    changes = {k: v for k, v in (("pos_weight", pos_weight), ("steps", steps), ("crop", crop),
                                 ("threads", threads)) if v is not None}
    bad = [f"{k} {v}" for k, v in changes.items() if not v > 0]
    if bad:
        raise ValueError(f"{', '.join(bad)}: must be > 0")
    return replace(PROFILES["paper"], **changes)


def train_variant(out: str | Path, cfg: TrainConfig, members=None, n_members: int = 3,
                  progress: bool = True) -> Path | None:
    """Train the variant's members (all, writing the manifest, or only ``members``, writing
    none) into ``out``; returns the folder once the manifest is written, else None."""
    # a variant is a new recipe: uncalibrated (0.5) until mapexrl.prediction.calibrate says
    return train_ensemble(out, train_cfg=cfg, n_members=n_members, progress=progress,
                          wall_threshold=0.5, wall_rule="threshold", plain_wall_threshold=0.5,
                          only=members)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mapexrl.prediction.variant", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, help="folder of the variant's weights")
    ap.add_argument("--pos-weight", type=float, default=None, help="BCE weight on walls (stage 01: 2)")
    ap.add_argument("--steps", type=int, default=None, help="steps per member (stage 01: 1600)")
    ap.add_argument("--crop", type=int, default=None, help="crop side, 0.2 m cells (stage 01: 128)")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (stage 01: 2)")
    ap.add_argument("--members", default=None,
                    help="comma-separated member indices to train now (no manifest is written)")
    a = ap.parse_args(argv)
    try:
        members = None if a.members is None else [int(k) for k in a.members.split(",")]
    except ValueError:
        ap.error(f"--members {a.members!r}: expected comma-separated integers such as 0,2")
    try:
        cfg = variant_config(a.pos_weight, a.steps, a.crop, a.threads)
        done = train_variant(a.out, cfg, members)
    except ValueError as err:
        ap.error(str(err))
    print(f"finished: {done}" if done else "members done; rerun without --members to write the "
                                           "manifest")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
