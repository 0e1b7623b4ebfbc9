"""Does another uncertainty rank the ensemble's wrong cells better? A diagnostic for the AUROC
bar (docs/deviations.md): on the test snapshots of mapexrl.prediction.quality, the AUROC of

* ``base``: the committed ensemble's variance across members (what the planners use);
* ``diverse``: member k sees the map under a different flip (identity, left-right, up-down),
  which decorrelates the members at no extra cost;
* ``p1p``: the Bernoulli variance of the mean, p(1 - p).

    python tools/auroc_variants.py      # writes results/predictor/auroc_variants.md
"""
import time, numpy as np, torch
from mapexrl import evaluation
from mapexrl.sources import maps_for
from mapexrl.prediction import quality
from mapexrl.prediction.ensemble import EnsemblePredictor
from mapexrl.prediction.data import FACTOR
from mapexrl.predictors import copy_known

class Diverse(EnsemblePredictor):
    """member k sees the map flipped by transform k (identity, left-right, up-down)."""
    T = [lambda x: x, lambda x: torch.flip(x, (-1,)), lambda x: torch.flip(x, (-2,))]
    @torch.inference_mode()
    def coarse_probabilities(self, observed):
        from mapexrl.prediction.data import coarse_input
        c = coarse_input(observed); h, w = c.shape[1:]
        x = np.zeros((1, 2, h + (-h) % 8, w + (-w) % 8), np.float32); x[0, 1] = 1.0; x[0, :, :h, :w] = c / 4.0
        x = torch.from_numpy(x).to(self.device, self.dtype).contiguous(memory_format=torch.channels_last)
        outs = []
        for k, net in enumerate(self.members):
            t = self.T[k % 3]
            outs.append(t(torch.sigmoid(net(t(x).contiguous(memory_format=torch.channels_last)).float()))[0, :, :h, :w])
        return torch.cat(outs)

class Entropy(EnsemblePredictor):
    def predict(self, observed):
        mean, var = super().predict(observed)
        v = mean * (1 - mean); copy_known(observed, mean, v)
        return mean, v

t = time.perf_counter()
test = maps_for("test").maps
snaps = quality.test_snapshots(test, evaluation.load_eval_starts(test), n_starts=3)
q = quality.evaluate_quality(test, snaps, {"base": EnsemblePredictor(), "diverse": Diverse(), "p1p": Entropy()})
table = quality.quality_table(q)
table = table[[c for c in table.columns if "AUROC" in c or c in ("base", "diverse")]]
print(table.round(3).to_string())
print(q.groupby("method")[["iou", "auroc", "auroc_tol"]].mean().round(3))
d = Diverse(); obs = snaps[0]["observed"]; d.predict(obs); t0 = time.perf_counter(); [d.predict(obs) for _ in range(5)]
print("diverse call ms", (time.perf_counter() - t0) / 5 * 1000, "total s", time.perf_counter() - t)
from mapexrl.config import REPO_ROOT
from mapexrl.tables import df_to_markdown
means = q.groupby("method")[["iou", "auroc", "auroc_tol"]].mean()
(REPO_ROOT / "results" / "predictor" / "auroc_variants.md").write_text(
    "Command: `python tools/auroc_variants.py` (2-core CPU). AUROC of each uncertainty for the "
    f"cells where the binarised mean is wrong, {len(snaps)} test snapshots; `(50 cm)`: errors the "
    "metric forgives are not counted.\n\n" + df_to_markdown(table) + "\n\nMeans over snapshots:\n\n"
    + df_to_markdown(means) + "\n")
