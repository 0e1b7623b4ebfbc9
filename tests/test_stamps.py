"""The committed stamps stay true: each hashes what its stage reads (its notebook's code, the
library modules it imports, its inputs, its parameters), and a stale one fails here, so that a
fresh clone's ./reproduce.sh skips every stage only when the committed outputs are current."""
from mapexrl import pipeline
from mapexrl.config import REPO_ROOT

#: the parameters of the committed (paper-profile, KTH) run
PARAMS = {"profile": "paper", "data_dir": None, "kth": True}


def test_a_stage_reads_its_notebook_and_the_modules_it_imports():
    paths = pipeline.stage_paths("paper", kth=True)
    stage = {st.name: st for st in pipeline.STAGES}["04_evaluate"]
    reads = {p.relative_to(REPO_ROOT).as_posix() for p in pipeline.stage_reads(stage, paths)}
    assert "notebooks/04_evaluate.py" in reads
    # imported by the notebook, and imported by what it imports
    assert {"mapexrl/evaluation.py", "mapexrl/tables.py", "mapexrl/simulator.py",
            "mapexrl/lidar.py", "mapexrl/__init__.py"} <= reads
    assert "weights/policies/mapexrl/policy.pt" in reads and "mapexrl/data" in reads
    # every trained method's policy file (a retrained policy reruns the stage), the lookahead
    # successors included: before session 26 the list was written out and had missed them
    from mapexrl.registry import TRAINED
    assert {f"weights/policies/{name}/policy.pt" for name in TRAINED} <= reads
    assert {"mapexrl_plus_lookahead", "no_pred_plus_lookahead"} <= set(TRAINED)
    maps_stage = {st.name: st for st in pipeline.STAGES}["00_maps"]
    assert "mapexrl/study_view.py" not in {p.relative_to(REPO_ROOT).as_posix()
                                           for p in pipeline.stage_reads(maps_stage, paths)}


def test_every_stage_has_a_committed_stamp_and_none_is_stale():
    paths = pipeline.stage_paths("paper", kth=True)
    missing = [st.name for st in pipeline.STAGES if not paths.stamp(st.name).exists()]
    assert not missing, f"no committed stamp for {missing}: run ./reproduce.sh --only {' '.join(missing)}"
    stale = [st.name for st in pipeline.STAGES
             if paths.stamp(st.name).read_text() != pipeline.stage_stamp(st, PARAMS, paths)]
    assert not stale, (f"stale committed stamps {stale}: what these stages read changed since "
                       f"their outputs were made; rerun ./reproduce.sh --only {' '.join(stale)} "
                       f"and commit the outputs")
