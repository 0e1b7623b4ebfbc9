"""Reading the exported policy files of the successors (:mod:`mapexrl.rl.plus_lookahead`,
:mod:`mapexrl.rl.plus_rollout`): one place for the checks every format shares, so that a missing
or foreign file is a clear error naming the file, never a traceback from inside torch."""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import torch


def read_policy(path: str | Path, fmt: str, what: str, missing: str,
                build: Callable[[dict], torch.nn.Module]) -> tuple[torch.nn.Module, dict]:
    """The network ``build(saved)`` makes from the file at ``path`` (in eval mode) and the file's
    contents. FileNotFoundError ``"{missing} at {path}: ..."``-style (``missing`` is the whole
    message) when there is no file; ValueError ``"{path}: not a {what} (...)"`` when it is not of
    format ``fmt`` or ``build`` fails on it."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(missing)
    try:
        saved = torch.load(path, map_location="cpu", weights_only=False)
        if not isinstance(saved, dict) or saved.get("format") != fmt:
            raise ValueError(f"format {saved.get('format') if isinstance(saved, dict) else None!r}")
        net = build(saved)
    except Exception as err:
        raise ValueError(f"{path}: not a {what} ({type(err).__name__}: {err})") from None
    return net.eval(), saved
