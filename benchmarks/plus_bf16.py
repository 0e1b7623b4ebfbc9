"""Does bf16 autocast speed up MapExRL+'s gradient step on this CPU? (issue 15, item 6)

Times :meth:`mapexrl.rl.plus.SACLearner.update` and :meth:`~mapexrl.rl.plus.DQNLearner.update`
with the full profile's networks and batch on a buffer of synthetic observations (the step's cost
does not depend on their content), fp32 and bf16 alternately, and writes
``results/plus/bf16_gradient_step.json`` with the command, the machine and its load average.

    python -m benchmarks.plus_bf16 [--steps 20] [--repeats 3] [--threads 2]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from dataclasses import replace

import numpy as np
import torch

from mapexrl.config import REPO_ROOT
from mapexrl.rl import plus


def synthetic_buffer(cfg: plus.PlusConfig, n: int = 512, n_slots: int = 10) -> plus.ReplayBuffer:
    rng = np.random.default_rng(0)
    buf = plus.ReplayBuffer(n, n_slots)
    e = plus.empty_observation(n_slots)
    for _ in range(n // 16):
        obs = [{"map": rng.integers(0, 256, e["map"].shape, dtype=np.uint8),
                "slots": rng.random(e["slots"].shape, dtype=np.float32),
                "valid": (np.arange(n_slots) < rng.integers(1, n_slots + 1)).astype(np.float32),
                "budget": rng.random(1, dtype=np.float32)} for _ in range(16)]
        buf.add_episode(obs, [0] * 16, [0] * 16, rng.random(16).astype(np.float32), 1.0, True)
    return buf


def time_steps(algorithm: str, bf16: bool, steps: int, buf, seed: int = 0) -> float:
    """Seconds per gradient step (after 2 warm-up steps)."""
    cfg = replace(plus.PROFILES["full"], algorithm=algorithm, bf16=bf16)
    torch.manual_seed(seed)
    learner = plus.LEARNERS[algorithm](cfg)
    gen = torch.Generator().manual_seed(seed)
    state = plus.RunState()
    batches = [plus._sample(buf, cfg, replace(state, grad_steps=i)) for i in range(steps + 2)]
    for b in batches[:2]:
        learner.update(b, gen)
    t = time.perf_counter()
    for b in batches[2:]:
        learner.update(b, gen)
    return (time.perf_counter() - t) / steps


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    buf = synthetic_buffer(plus.PROFILES["full"])
    load_before = os.getloadavg()
    times = {f"{a}_{'bf16' if bf else 'fp32'}": [] for a in ("sac", "dqn") for bf in (False, True)}
    for _ in range(args.repeats):  # alternate, so that a change of load hits both alike
        for key in times:
            a, kind = key.split("_")
            times[key].append(time_steps(a, kind == "bf16", args.steps, buf))
    med = {k: float(np.median(v)) for k, v in times.items()}
    out = {"seconds_per_step_median": med, "seconds_per_step_all": times,
           "bf16_speedup": {a: med[f"{a}_fp32"] / med[f"{a}_bf16"] for a in ("sac", "dqn")},
           "batch_size": plus.PROFILES["full"].batch_size, "threads": args.threads,
           "command": "python -m benchmarks.plus_bf16 " + " ".join(argv or sys.argv[1:]),
           "machine": f"{platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}",
           "cpu_flags_bf16": "avx512_bf16" in open("/proc/cpuinfo").read()
           if os.path.exists("/proc/cpuinfo") else None,
           "load_average_before_after": [load_before, os.getloadavg()],
           "date": time.strftime("%Y-%m-%d %H:%M:%S %Z")}
    path = REPO_ROOT / "results" / "plus" / "bf16_gradient_step.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps({k: out[k] for k in ("seconds_per_step_median", "bf16_speedup")}, indent=1))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
