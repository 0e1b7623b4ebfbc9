"""Where are the ensemble's wrong cells? A profile for the AUROC bar (docs/deviations.md).

On the test snapshots of mapexrl.prediction.quality (unknown cells of the building), per coverage
level: the error rate of the binarised mean, the share of true walls and of predicted walls, the
share of errors that are missed walls, and the AUROC for "wrong" of the ensemble variance (the bar),
of the mean probability itself and of the distance to the nearest known cell.

    python tools/auroc_error_profile.py     # -> results/predictor/auroc_error_profile.md
"""
import time

import numpy as np
import pandas as pd
from scipy import ndimage

from mapexrl import evaluation
from mapexrl.config import REPO_ROOT
from mapexrl.grid import UNKNOWN
from mapexrl.prediction import quality
from mapexrl.prediction.ensemble import EnsemblePredictor
from mapexrl.sources import maps_for
from mapexrl.tables import df_to_markdown

t0 = time.perf_counter()
test = maps_for("test").maps
by_id = {m.map_id: m for m in test}
snaps = quality.test_snapshots(test, evaluation.load_eval_starts(test), n_starts=3)
ensemble = EnsemblePredictor()
rows = []
for s in snaps:
    m, obs = by_id[s["map"]], s["observed"]
    unknown = (obs == UNKNOWN) & m.building_mask
    mean, var = ensemble.predict(obs)
    walls = mean >= 0.5
    wrong = (walls != m.ground_truth)[unknown]
    truth = m.ground_truth[unknown]
    dist = ndimage.distance_transform_edt(obs == UNKNOWN)[unknown]
    rows.append({"level": s["level"], "error rate": wrong.mean(), "true walls": truth.mean(),
                 "predicted walls": walls[unknown].mean(),
                 "missed walls / errors": (wrong & truth).sum() / max(wrong.sum(), 1),
                 "AUROC variance": quality.auroc(var[unknown], wrong),
                 "AUROC mean p": quality.auroc(mean[unknown], wrong),
                 "AUROC distance to known": quality.auroc(dist, wrong)})
df = pd.DataFrame(rows)
table = pd.concat([df.groupby("level").mean(), df.drop(columns="level").mean().to_frame("all").T])
text = ("# Where the ensemble is wrong (unknown cells of the building, test snapshots)\n\n"
        f"Command: `python tools/auroc_error_profile.py` (2-core CPU, {time.perf_counter() - t0:.0f} s, "
        f"{len(snaps)} snapshots; means over snapshots).\n\n" + df_to_markdown(table, digits=3) + "\n")
(REPO_ROOT / "results" / "predictor" / "auroc_error_profile.md").write_text(text)
print(text)
