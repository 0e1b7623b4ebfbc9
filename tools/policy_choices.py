"""Which of the top-N slots does a trained frontier policy pick, and how often is it MapEx's pick?

    python tools/policy_choices.py [--method mapexrl] [--maps test] [--starts 3] [--predictor ensemble]
                                   [--policy weights/policies/mapexrl/checkpoint/model.zip]

Slots are ordered by prediction score (slot 0 = highest); MapEx picks the frontier of highest
MapEx score. Prints the slot histogram and the agreement with MapEx per map. A diagnostic, not a
table of the paper.
"""
from __future__ import annotations

import argparse
import collections

import numpy as np


def main(argv=None) -> int:
    from mapexrl import evaluation
    from mapexrl.observation import decision_slots
    from mapexrl.registry import make_planner, make_predictor
    from mapexrl.simulator import Simulator
    from mapexrl.sources import maps_for

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--method", default="mapexrl")
    ap.add_argument("--maps", default="test")
    ap.add_argument("--starts", type=int, default=3)
    ap.add_argument("--predictor", default="ensemble")
    ap.add_argument("--policy", help="a policy.pt, or an SB3 model.zip (e.g. a checkpoint's), to "
                                     "use instead of the committed policy")
    args = ap.parse_args(argv)
    if args.policy:
        import tempfile
        from pathlib import Path

        from mapexrl.rl import agents, checkpoints
        cls = {"mapexrl": agents.SACFrontierPlanner, "no_pred": agents.NoPredPlanner}[args.method]
        path = Path(args.policy)
        if path.suffix == ".zip":  # a full SB3 model (a checkpoint): take its policy
            path = checkpoints.export_policy(path, Path(tempfile.mkdtemp()) / "policy.pt")
        planner = cls(path)
    else:
        planner = make_planner(args.method)
    ms = maps_for(args.maps).maps
    starts = evaluation.load_eval_starts(ms, args.starts)
    total = collections.Counter()
    for m in ms:
        sim = Simulator(m, make_predictor(args.predictor, m))
        hist, agree, n, rewards = collections.Counter(), 0, 0, []
        for i, start in enumerate(starts[m.map_id]):
            planner.reset(i)
            sim.reset(start)
            while (d := sim.decide()) is not None:
                k = planner.choose(d)
                slots = decision_slots(d, planner.cfg, planner.use_prediction)
                hist[int(np.flatnonzero(slots.index == k)[0]) if k in slots.index else -1] += 1
                score = np.where(d.candidate, d.mapex_score, -np.inf)
                agree += int(k == int(np.argmax(score)))
                n += 1
                sim.drive(d, k)
            rewards.append(sim.reward)
        total.update(hist)
        print(f"{m.paper_name or m.map_id}: reward {np.mean(rewards):.0f}, {n} decisions, "
              f"MapEx's pick {agree / max(n, 1):.0%}, slots {dict(sorted(hist.items()))}")
    print(f"all maps: slots {dict(sorted(total.items()))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
