"""Which maps each ensemble member trains on.

The main ensemble follows the paper's protocol: the 9 training maps plus generated plans, the
three members on different subsets (member k leaves out every third KTH map and every third
generated plan, starting at k). The building-held-out ensembles drop every floor of one test
building from the KTH part.
"""
from __future__ import annotations

from dataclasses import dataclass

from ..maps import building_of, split_ids
from ..sources import GENERATED_SEEDS

#: seeds of the generated plans added to predictor training (disjoint from the stand-in seeds)
PREDICTOR_GENERATED_SEEDS = range(50_000, 50_024)


@dataclass(frozen=True)
class MemberSet:
    kth: tuple[str, ...]
    generated: tuple[int, ...]


def ensemble_sets(n_members: int = 3, held_out_building: str | None = None,
                  kth_ids: list[str] | None = None, generated_seeds=PREDICTOR_GENERATED_SEEDS
                  ) -> list[MemberSet]:
    kth = sorted(kth_ids if kth_ids is not None else split_ids("train"))
    if held_out_building is not None:
        kth = [i for i in kth if building_of(i) != held_out_building]
    gen = list(generated_seeds)
    assert not set(gen) & set(GENERATED_SEEDS["test"]) and not set(gen) & set(GENERATED_SEEDS["train"])
    out = []
    for k in range(n_members):
        out.append(MemberSet(kth=tuple(m for i, m in enumerate(kth) if n_members < 2 or i % n_members != k),
                             generated=tuple(s for i, s in enumerate(gen) if i % n_members != k)))
    return out
