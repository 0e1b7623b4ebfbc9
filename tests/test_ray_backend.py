"""The evaluation runner on a real local Ray instance (optional: runs where Ray is installed,
``MAPEXRL_WITH_RAY=1 environment/setup_env.sh``): the same rows as joblib's local processes."""
import pandas as pd
import pytest

from mapexrl import evaluation
from mapexrl.generator import generate_floor_plan, write_mapex
from mapexrl.maps import load_map

ray = pytest.importorskip("ray", reason="Ray not installed (MAPEXRL_WITH_RAY=1 environment/setup_env.sh)")


def test_ray_backend_gives_joblib_rows(tmp_path):
    for i, name in enumerate(["alpha", "beta"]):
        write_mapex(generate_floor_plan(20 + i, height_m=13.0, width_m=40.0, map_id=name,
                                        exterior_doors=0), tmp_path / "maps")
    ms = [load_map(n, tmp_path / "maps") for n in ("alpha", "beta")]
    eps = evaluation.episodes_for(["nearest", "random"], evaluation.load_eval_starts(ms, n=2, seed=1),
                                  seed=1)
    rows = {}
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        spec = evaluation.RunSpec(out_dir=str(tmp_path / "ray"), data_dir=str(tmp_path / "maps"))
        rows["ray"] = evaluation.evaluate(eps, spec, n_jobs=2, backend="ray", progress=False)
    finally:
        ray.shutdown()
    spec = evaluation.RunSpec(out_dir=str(tmp_path / "loky"), data_dir=str(tmp_path / "maps"))
    rows["loky"] = evaluation.evaluate(eps, spec, n_jobs=2, progress=False)
    assert len(rows["ray"]) == len(eps) == 8
    same = [c for c in rows["ray"].columns if c != "wall_time_s"]
    pd.testing.assert_frame_equal(rows["ray"][same], rows["loky"][same])
