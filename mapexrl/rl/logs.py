"""A training run's logged scalars (SB3's TensorBoard events) as one table."""
from __future__ import annotations

from pathlib import Path

import pandas as pd
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator


def training_log(run_dir: str | Path) -> pd.DataFrame:
    """Every scalar SB3 logged for a run, from its TensorBoard event files: columns ``step``
    (environment steps), ``tag`` (e.g. ``rollout/ep_rew_mean``), ``value``, ``wall_time`` and
    ``invocation`` (0, 1, ... for a run resumed after interruptions). Where an interrupted
    invocation logged past the checkpoint the next one resumed from, the later values are kept."""
    files = sorted(Path(run_dir, "logs").glob("events.out.tfevents.*"),
                   key=lambda f: float(f.name.split(".")[3]))  # by creation time
    frames = []
    for k, f in enumerate(files):
        acc = EventAccumulator(str(f), size_guidance={"scalars": 0})
        acc.Reload()
        rows = [(e.step, tag, e.value, e.wall_time) for tag in acc.Tags()["scalars"]
                for e in acc.Scalars(tag)]
        frames.append(pd.DataFrame(rows, columns=["step", "tag", "value", "wall_time"]).assign(invocation=k))
    if not frames:
        return pd.DataFrame(columns=["step", "tag", "value", "wall_time", "invocation"])
    for k in range(len(frames) - 1):  # drop what a later invocation redid
        later = [fr.step.min() for fr in frames[k + 1:] if len(fr)]
        if later:
            frames[k] = frames[k][frames[k].step < min(later)]
    return pd.concat(frames, ignore_index=True).sort_values(["tag", "step"], ignore_index=True)
