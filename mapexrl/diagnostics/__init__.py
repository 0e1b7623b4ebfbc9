"""Diagnostics behind ``results/diagnostics/`` and the AUROC reports of ``results/predictor/``
(stage 06, ``notebooks/06_diagnostics.ipynb``). Not tables of the paper: measurements that explain
ours.

| module | what |
|---|---|
| :mod:`.pairs` | paired reward differences (same map and start) between methods, and their figure |
| :mod:`.predictor` | the ensemble's errors and uncertainty (AUROC reports), on training versus test maps |
| :mod:`.policies` | what the trained frontier policies see and pick |
"""
