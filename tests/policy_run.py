"""Run a tiny SAC training in its own process (the kill -9 test starts and kills this)."""
import sys
from dataclasses import replace

from pathlib import Path

from mapexrl.envs import FrontierExplorationEnv
from mapexrl.generator import generate_floor_plan
from mapexrl.maps import map_from_raw
from mapexrl.registry import predictor_factory
from mapexrl.rl.training import PROFILES, train

if __name__ == "__main__":
    out, steps = sys.argv[1], int(sys.argv[2])
    plan = generate_floor_plan(7, height_m=13.0, width_m=40.0, exterior_doors=0)
    m = map_from_raw(plan.map_id, plan.occ_map, plan.valid_space)
    cfg = replace(PROFILES["sac"]["quick"], total_steps=steps, checkpoint_every=20, threads=1)
    train("sac", lambda: FrontierExplorationEnv(maps=[m], predictor=predictor_factory("observed")),
          cfg, Path(out), "mapexrl", progress=False)
