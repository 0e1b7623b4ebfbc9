"""The ensemble predictor (SPEC section 4): 3 members, mean and variance, known cells copied.

A weights folder holds ``manifest.json`` (model config, members, the maps each member saw) and one
sub-folder per member with ``weights.pt``. Inference runs on the 0.2 m predictor grid (2 x 2
blocks of simulator cells) and is upsampled to the simulator grid by repetition; CPU by default,
the GPU when one is present (``device=None``).
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch

from ..artifacts import PREDICTOR_WEIGHTS
from ..predictors import Predictor, copy_known
from ..sources import generated_map, maps_for
from ..walls import WALL_RULES
from .data import DEFAULT_CACHE, DataConfig, build_dataset, coarse_input, to_fine
from .model import ModelConfig, load_network
from .sets import PREDICTOR_GENERATED_SEEDS, MemberSet, ensemble_sets
from .train import PROFILES, TrainConfig, train_member

#: the committed ensemble's folder (:data:`mapexrl.artifacts.PREDICTOR_WEIGHTS`)
DEFAULT_WEIGHTS = PREDICTOR_WEIGHTS


def cpu_has_bf16() -> bool:
    """Whether this CPU runs bfloat16 convolutions natively (oneDNN's check)."""
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def default_device() -> torch.device:
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


#: the environment variable that sets :class:`EnsemblePredictor`'s precision where none is given
PRECISION_ENV = "MAPEXRL_PREDICTOR_PRECISION"
#: what it and ``precision=`` accept
PRECISIONS = ("fp32", "bf16", "auto")


def default_precision() -> str:
    """``$MAPEXRL_PREDICTOR_PRECISION``, else ``"fp32"``: the same numbers on every CPU (with
    ``"auto"`` a CPU with native bfloat16 runs bf16, and its episodes differ from fp32 ones)."""
    value = os.environ.get(PRECISION_ENV, "fp32")
    if value not in PRECISIONS:
        raise ValueError(f"${PRECISION_ENV}={value!r}: expected one of {', '.join(PRECISIONS)}")
    return value


def resolve_precision(precision: str | None, device: torch.device) -> str:
    """``"fp32"`` or ``"bf16"`` for a requested precision (None: :func:`default_precision`) on
    ``device``; ``"auto"`` is bf16 on a CPU with native bf16 support, else fp32."""
    if precision is None:
        precision = default_precision()
    if precision == "auto":
        precision = "bf16" if (device.type == "cpu" and cpu_has_bf16()) else "fp32"
    if precision not in ("fp32", "bf16"):
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    return precision


#: the wall threshold a new ensemble of a profile records in its manifest (the probability at which
#: its mean is binarised for the IoU), as chosen on validation maps by :mod:`.calibrate`
#: (``results/predictor/wall_threshold_ridge.md``, the rule of :data:`WALL_RULE_OF_PROFILE`);
#: 0.5 for a profile not listed
WALL_THRESHOLDS = {"paper": 0.15}
#: the wall rule (:mod:`mapexrl.walls`) a new ensemble of a profile records; ``threshold`` for a
#: profile not listed (until session 19 every ensemble cut its mean at 0.35 with ``threshold``)
WALL_RULE_OF_PROFILE = {"paper": "ridge"}
#: the plain cut a new ensemble of a profile records as ``plain_wall_threshold`` for the uses that
#: need solid walls (``Predictor.plain_cut``; ``results/predictor/wall_threshold.md``)
PLAIN_WALL_THRESHOLDS = {"paper": 0.35}


class EnsemblePredictor(Predictor):
    """Mean and variance of the members' wall probabilities; ``wall_threshold`` and ``wall_rule``
    from the manifest (0.5 and ``threshold`` where it records none).

    Args:
        weights_dir: folder with ``manifest.json`` and the members' weights.
        device: torch device; None = the GPU when present, else the CPU.
        threads: CPU threads for inference (None leaves torch's setting).
        precision: ``"fp32"``, ``"bf16"``, or ``"auto"``: bfloat16 on a CPU with native bf16
            support (AVX512-BF16 / AMX, 3x faster there; probabilities within 0.02 of fp32),
            float32 otherwise and on a GPU. None (the default): ``$MAPEXRL_PREDICTOR_PRECISION``,
            else fp32, so that a run gives the same numbers on every CPU (until session 24 the
            default was ``"auto"``, and Table II depended on the machine's CPU).
    """

    name = "ensemble"

    def __init__(self, weights_dir: str | Path = DEFAULT_WEIGHTS, device: str | None = None,
                 threads: int | None = None, precision: str | None = None):
        self.weights_dir = Path(weights_dir)
        manifest_path = self.weights_dir / "manifest.json"
        if not manifest_path.exists():
            raise FileNotFoundError(
                f"{manifest_path}: no predictor weights here. Train them with "
                f"notebooks/01_train_predictor.ipynb (or mapexrl.prediction.ensemble."
                f"train_ensemble), or point weights_dir at a folder that has them.")
        self.manifest = json.loads(manifest_path.read_text())
        self.wall_threshold = float(self.manifest.get("wall_threshold", 0.5))
        if not 0.0 < self.wall_threshold < 1.0:
            raise ValueError(f"{manifest_path}: wall_threshold {self.wall_threshold} is not a "
                             f"probability in (0, 1)")
        self.wall_rule = str(self.manifest.get("wall_rule", "threshold"))
        if self.wall_rule not in WALL_RULES:
            raise ValueError(f"{manifest_path}: wall_rule {self.wall_rule!r} is not one of "
                             f"{', '.join(WALL_RULES)}")
        plain = self.manifest.get("plain_wall_threshold")
        if plain is not None:
            self.plain_wall_threshold = float(plain)
            if not 0.0 < self.plain_wall_threshold < 1.0:
                raise ValueError(f"{manifest_path}: plain_wall_threshold {plain} is not a "
                                 f"probability in (0, 1)")
        self.device = torch.device(device) if device else default_device()
        if threads is not None:
            torch.set_num_threads(threads)
        self.precision = precision = resolve_precision(precision, self.device)
        self.dtype = torch.bfloat16 if precision == "bf16" else torch.float32
        self.members = []
        for member in self.manifest["members"]:
            net = load_network(self.weights_dir / member["dir"] / "weights.pt",
                               self.manifest["model"])
            net.eval().to(self.device, self.dtype)
            if self.device.type == "cpu":
                net = net.to(memory_format=torch.channels_last)
            self.members.append(net)

    @torch.inference_mode()
    def coarse_probabilities(self, observed: np.ndarray) -> torch.Tensor:
        """[M, h, w] each member's wall probability on the 0.2 m predictor grid."""
        c = coarse_input(observed)
        h, w = c.shape[1:]
        # pad to a multiple of 8 here (as unknown), so the network keeps channels-last tensors
        x = np.zeros((1, 2, h + (-h) % 8, w + (-w) % 8), np.float32)
        x[0, 1] = 1.0
        x[0, :, :h, :w] = c / 4.0
        x = torch.from_numpy(x).to(self.device, self.dtype)
        if self.device.type == "cpu":
            x = x.contiguous(memory_format=torch.channels_last)
        return torch.cat([torch.sigmoid(net(x).float())[0, :, :h, :w] for net in self.members])

    def predict(self, observed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        H, W = observed.shape
        probs = self.coarse_probabilities(observed)
        # mean and (population) variance on the coarse grid, then repeated to 0.1 m cells
        both = torch.stack([probs.mean(0), probs.var(0, unbiased=False)]).float().cpu().numpy()
        both = to_fine(both, (H, W))
        mean, var = np.ascontiguousarray(both[0]), np.ascontiguousarray(both[1])
        copy_known(observed, mean, var)
        return mean, var


def member_map_ids(st: MemberSet) -> list[str]:
    """The map ids a member trains on: its KTH maps, then its generated plans."""
    return list(st.kth) + [f"gen_{g:05d}" for g in st.generated]


def member_datasets(data_cfg: DataConfig, generated_seeds, n_members: int = 3,
                    held_out_building: str | None = None, data_dir=None,
                    cache_dir: str | Path | None = None, progress: bool = True
                    ) -> tuple[dict, list[MemberSet], bool]:
    """The training snapshots of every map some member needs (built or read from the cache), each
    member's maps (:func:`.sets.ensemble_sets`), and whether the KTH maps were found. Without
    KTH data the generated training stand-ins take the KTH maps' place."""
    kth = maps_for("train", data_dir, announce=False)
    kth_ids = [m.map_id for m in kth.maps] if kth.kth else []
    sets = ensemble_sets(n_members, held_out_building, kth_ids=kth_ids,
                         generated_seeds=generated_seeds)
    if not kth.kth:
        sets = [replace(s, kth=tuple(m.map_id for i, m in enumerate(kth.maps)
                                     if n_members < 2 or i % n_members != k))
                for k, s in enumerate(sets)]
    by_id = {m.map_id: m for m in kth.maps}
    for s in sorted({g for st in sets for g in st.generated}):
        m = generated_map(s)
        by_id[m.map_id] = m
    needed = sorted({i for st in sets for i in member_map_ids(st)})
    data = {d.map_id: d for d in build_dataset([by_id[i] for i in needed], data_cfg,
                                               cache_dir=Path(cache_dir or DEFAULT_CACHE),
                                               progress=progress)}
    return data, sets, bool(kth.kth)


def train_ensemble(out_dir: str | Path = DEFAULT_WEIGHTS, profile: str = "paper", seed: int = 0,
                   held_out_building: str | None = None, data_dir=None, n_members: int = 3,
                   train_cfg: TrainConfig | None = None, model_cfg: ModelConfig = ModelConfig(),
                   data_cfg: DataConfig | None = None, progress: bool = True,
                   generated_seeds=None, cache_dir: str | Path | None = None,
                   wall_threshold: float | None = None, only=None,
                   wall_rule: str | None = None,
                   plain_wall_threshold: float | None = None) -> Path | None:
    """Build (or load from the cache) the training snapshots, train the members, write the
    manifest. Resumable: finished members are kept, a member in progress resumes from its
    checkpoint. ``wall_threshold`` / ``wall_rule`` / ``plain_wall_threshold``: what the manifest records
    (default: the profile's, :data:`WALL_THRESHOLDS` / :data:`WALL_RULE_OF_PROFILE` /
    :data:`PLAIN_WALL_THRESHOLDS`). ``only``: train just these member indices and write no manifest
    (so that members can train in parallel processes; a last call without it finds them finished
    and writes the manifest). Returns the weights folder, or None when ``only`` was given."""
    out = Path(out_dir)
    manifest_path = out / "manifest.json"
    if manifest_path.exists() and all((out / m["dir"] / "weights.pt").exists()
                                      for m in json.loads(manifest_path.read_text())["members"]):
        return out  # finished: keep its manifest (and the timings recorded when it was built)
    if only is not None:
        bad = sorted(set(only) - set(range(n_members)))
        if bad:
            raise ValueError(f"member indices {bad}: the ensemble has {n_members} "
                             f"(0..{n_members - 1})")
    train_cfg = train_cfg or replace(PROFILES[profile], seed=seed)
    if data_cfg is None:
        data_cfg = DataConfig(seed=seed) if profile == "paper" else \
            DataConfig(seed=seed, planners=("nearest",), starts_per_map=1, budget_steps=150)
    gen_seeds = generated_seeds if generated_seeds is not None else (
        PREDICTOR_GENERATED_SEEDS if profile == "paper" else PREDICTOR_GENERATED_SEEDS[:3])
    t0 = time.perf_counter()
    data, sets, kth = member_datasets(data_cfg, gen_seeds, n_members, held_out_building, data_dir,
                                      cache_dir, progress)
    data_time = time.perf_counter() - t0
    members = []
    t1 = time.perf_counter()
    for k, st in enumerate(sets):
        if only is not None and k not in only:
            continue
        ids = member_map_ids(st)
        member_dir = out / f"member_{k}"
        train_member([data[i] for i in ids], member_dir, replace(train_cfg, seed=seed * 1000 + k),
                     model_cfg, progress=progress, desc=f"member {k}",
                     extra={"kth_maps": list(st.kth), "generated_seeds": list(st.generated)})
        members.append({"dir": member_dir.name, "kth_maps": list(st.kth),
                        "generated_seeds": list(st.generated)})
    if only is not None:
        return None
    manifest = {"model": model_cfg.to_dict(), "train": asdict(train_cfg), "data": asdict(data_cfg),
                "profile": profile, "seed": seed, "held_out_building": held_out_building,
                "wall_threshold": (wall_threshold if wall_threshold is not None
                                   else WALL_THRESHOLDS.get(profile, 0.5)),
                "wall_rule": (wall_rule if wall_rule is not None
                              else WALL_RULE_OF_PROFILE.get(profile, "threshold")),
                "plain_wall_threshold": (plain_wall_threshold if plain_wall_threshold is not None
                                         else PLAIN_WALL_THRESHOLDS.get(profile)),
                "kth": kth, "members": members,
                "n_snapshots": int(sum(len(d.inputs) for d in data.values())),
                "data_time_s": round(data_time, 1), "train_time_s": round(time.perf_counter() - t1, 1)}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return out
