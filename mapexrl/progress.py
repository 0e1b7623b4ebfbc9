"""The progress bar of every long loop of the library: :class:`tqdm.auto.tqdm`, except under
the pipeline (``./reproduce.sh``), which sets ``MAPEXRL_PROGRESS=text`` for its notebook kernels
and copies their stderr to the terminal: there the bars are plain text (a notebook widget would
never reach the terminal), refreshed at most every :data:`TEXT_INTERVAL_S` seconds so that the
executed notebooks, which keep the text, stay small."""
from __future__ import annotations

import os

from tqdm import std
from tqdm.auto import tqdm as _auto

#: environment variable that selects plain-text bars (value ``"text"``)
PROGRESS_ENV = "MAPEXRL_PROGRESS"
TEXT_INTERVAL_S = 5.0


class TextTqdm(std.tqdm):
    """Plain-text tqdm (to stderr) that refreshes at most every :data:`TEXT_INTERVAL_S` s."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("mininterval", TEXT_INTERVAL_S)
        kwargs.setdefault("ascii", True)
        super().__init__(*args, **kwargs)


def _choose():
    return TextTqdm if os.environ.get(PROGRESS_ENV) == "text" else _auto


tqdm = _choose()
