"""Atomic training checkpoints, the exported policy file and its loader.

A checkpoint folder holds ``model.zip`` (+ ``replay_buffer.pkl`` for SAC) and ``step.json``
(environment steps, wall and CPU time so far). The exported policy (``policy.pt``) is SB3's
policy format without the optimizer state; for SAC it holds the actor only (``"parts": "actor"``:
what evaluation needs: 1.94 of the full policy's 6.83 MB for the committed ones), for PPO the
whole policy. Loaded, an actor-only policy has untrained critics: read no Q value from it.
"""
from __future__ import annotations

import json
import os
import pickle
import time
import types
from pathlib import Path

import torch
from stable_baselines3.common.callbacks import BaseCallback

#: classes that moved since committed policies were exported: old (module, name) -> new module
MOVED_CLASSES = {("mapexrl.policies", "MapEncoderExtractor"): "mapexrl.rl.extractor"}


class Clock:
    """Wall and CPU time of a run across invocations: what the checkpoint it resumed from had
    recorded plus this invocation's (the time lost after the last checkpoint of a killed
    invocation is not counted: it was redone)."""

    def __init__(self, before: dict):
        self.wall0, self.cpu0 = float(before.get("wall_s", 0.0)), float(before.get("cpu_s", 0.0))
        self.invocations = int(before.get("invocations", 0)) + 1
        self.t, self.cpu = time.perf_counter(), time.process_time()

    def totals(self) -> dict:
        return {"wall_s": round(self.wall0 + time.perf_counter() - self.t, 1),
                "cpu_s": round(self.cpu0 + time.process_time() - self.cpu, 1)}


def save_checkpoint(model, folder: Path, replay: bool, times: dict | None = None) -> None:
    """Model (+ replay buffer), then ``step.json``: each file replaced atomically."""
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / "model.tmp.zip"
    model.save(tmp)
    if replay:
        tmp_rb = folder / "replay_buffer.tmp.pkl"
        model.save_replay_buffer(tmp_rb)
        os.replace(tmp_rb, folder / "replay_buffer.pkl")
    os.replace(tmp, folder / "model.zip")
    tmp_step = folder / "step.tmp.json"
    tmp_step.write_text(json.dumps({"num_timesteps": int(model.num_timesteps), **(times or {})}))
    os.replace(tmp_step, folder / "step.json")


class CheckpointCallback(BaseCallback):
    """Atomic checkpoints every ``every`` steps: model (+ replay buffer for off-policy
    algorithms) + step count + the training wall and CPU time (``clock``)."""

    def __init__(self, folder: Path, every: int, replay: bool, clock: Clock):
        super().__init__()
        self.folder, self.every, self.replay, self.clock = folder, every, replay, clock

    def _on_step(self) -> bool:
        if self.model.num_timesteps % self.every == 0:
            save_checkpoint(self.model, self.folder, self.replay,
                            {**self.clock.totals(), "invocations": self.clock.invocations})
        return True


def export_policy(model, path: str | Path) -> Path:
    """Write the policy of a trained SB3 model (or of its ``model.zip``) without the optimizer
    state and the training data, in SB3's policy file layout (``{"state_dict", "data"}``): for
    SAC the actor's weights only, marked ``"parts": "actor"`` (SB3's strict ``SACPolicy.load``
    refuses it: read it with :func:`load_policy`), for PPO the whole policy
    (``ActorCriticPolicy.load`` reads it)."""
    if isinstance(model, (str, Path)):
        from stable_baselines3 import PPO, SAC
        from stable_baselines3.common.save_util import load_from_zip_file
        data, _, _ = load_from_zip_file(model, device="cpu", load_data=True)
        algo = SAC if "tau" in data else PPO  # an off-policy algorithm
        model = algo.load(model, device="cpu")
    path = Path(path)
    tmp = path.with_suffix(".tmp")
    policy = model.policy
    if hasattr(policy, "actor") and hasattr(policy, "critic_target"):  # SAC: the actor only
        torch.save({"state_dict": actor_state(policy), "data": policy._get_constructor_parameters(),
                    "parts": "actor"}, tmp)
    else:
        policy.save(str(tmp))
    os.replace(tmp, path)
    return path


def actor_state(policy) -> dict:
    """The actor's part of an SAC policy's state dict (what choosing an action reads: its own
    feature extractor, as ``share_features_extractor=False`` gives it, and its heads)."""
    return {k: v for k, v in policy.state_dict().items() if k.startswith("actor.")}


def strip_to_actor(path: str | Path) -> Path:
    """Rewrite an exported SAC policy file in place without its critics (under a third of its size);
    the actions it chooses are unchanged. A file already stripped is left as it is."""
    path = Path(path)
    saved = torch.load(path, map_location="cpu", weights_only=False, pickle_module=_PICKLE)
    if saved.get("parts") != "actor":
        export_policy(types.SimpleNamespace(policy=load_policy(path, "sac")), path)
    return path


class _Unpickler(pickle.Unpickler):
    def find_class(self, module, name):
        return super().find_class(MOVED_CLASSES.get((module, name), module), name)


#: ``pickle`` as torch.load uses it, reading classes at their new place (:data:`MOVED_CLASSES`)
_PICKLE = types.SimpleNamespace(Unpickler=_Unpickler, load=pickle.load, __name__="pickle")


def load_policy(path: str | Path, kind: str):
    """A policy written by :func:`export_policy` (``kind`` "sac" or "ppo"), on the CPU, in
    evaluation mode; a clear error names the file when it is missing or is not such a policy.
    It is SB3's ``BasePolicy.load``, reading classes that moved (:data:`MOVED_CLASSES`), so the
    committed policies load unchanged."""
    from stable_baselines3.common.policies import MultiInputActorCriticPolicy
    from stable_baselines3.sac.policies import MultiInputPolicy
    path = Path(path)
    notebook = {"sac": "notebooks/02_train_mapexrl.ipynb",
                "ppo": "notebooks/03_train_motion_primitive.ipynb"}[kind]
    if not path.exists():
        variant = {"sac": "mapexrl|no_pred", "ppo": "motion_primitive"}[kind]
        raise FileNotFoundError(f"{path}: no trained policy; train it with {notebook} "
                                f"(python -m mapexrl train {variant})")
    cls = MultiInputPolicy if kind == "sac" else MultiInputActorCriticPolicy
    try:
        saved = torch.load(path, map_location="cpu", weights_only=False, pickle_module=_PICKLE)
        policy = cls(**saved["data"])
        if saved.get("parts") == "actor":  # exported without the critics (export_policy)
            missing, unexpected = policy.load_state_dict(saved["state_dict"], strict=False)
            if unexpected or any(k.startswith("actor.") for k in missing):
                raise KeyError(f"actor weights missing {[k for k in missing if k.startswith('actor.')]}"
                               f" or unexpected {unexpected}")
        else:
            policy.load_state_dict(saved["state_dict"])
    except Exception as err:  # a truncated download, a full model.zip, another algorithm
        raise ValueError(f"{path}: not a trained {kind.upper()} policy ({type(err).__name__}: "
                         f"{err}). A full SB3 model.zip becomes one with "
                         f"mapexrl.rl.checkpoints.export_policy(zip, path); otherwise retrain it "
                         f"with {notebook}") from None
    policy.set_training_mode(False)
    return policy
