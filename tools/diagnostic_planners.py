"""Hand-written frontier rules that separate what the No-Pred policy gains from its slot set.

MapExRL's N = 10 slots are the top-10 frontiers by *prediction* score (variance seen on the
predicted map / A* path length); No-Pred's are the top-10 by *utility* score (unknown cells seen on
the observed map / A* path length; docs/deviations.md). These rules use each set without learning:

* ``UtilityGreedy``: the frontier with the highest utility score (slot 0 of No-Pred's set);
* ``RandomUtilityTopN``: a uniform one of No-Pred's ten slots (seeded per episode), the
  counterpart of the Random row, which draws from MapExRL's slots;
* ``PredictionGreedy``: the frontier with the highest prediction score (slot 0 of MapExRL's set).

They are library rules now (``mapexrl.planners``; methods ``utility_greedy``,
``random_utility_top_n``, ``prediction_greedy``); this spelling stays for the episodes of
``results/diagnostics/``, which name them so.

    python -m mapexrl evaluate --maps test --predictor ensemble --out results/diagnostics/slot_rules \\
        --methods tools.diagnostic_planners:UtilityGreedy,tools.diagnostic_planners:RandomUtilityTopN,tools.diagnostic_planners:PredictionGreedy
"""
from mapexrl.planners import PredictionGreedy, RandomUtilityTopN, UtilityGreedy

__all__ = ["PredictionGreedy", "RandomUtilityTopN", "SHORT_NAMES", "UtilityGreedy"]


#: ``--methods`` spelling of each rule -> the short name the diagnostics tables and figure use
SHORT_NAMES = {f"tools.diagnostic_planners:{cls}": short for cls, short in (
    ("PredictionGreedy", "prediction_greedy"), ("RandomUtilityTopN", "random_utility"),
    ("UtilityGreedy", "utility_greedy"))}
