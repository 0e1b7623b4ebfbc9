"""The learned global map predictor: training data, network, training, ensemble, quality.

| module | what |
|---|---|
| :mod:`.data` | (observed, ground truth, building mask) snapshots from simulated exploration, cached |
| :mod:`.model` | the compact U-Net (0.2 m/cell, dilated bottleneck) |
| :mod:`.train` | training of one member and of an ensemble, with logs and checkpoints |
| :mod:`.ensemble` | :class:`EnsemblePredictor`, the :class:`~mapexrl.predictors.Predictor` |
| :mod:`.quality` | IoU versus coverage, the thickening baseline, variance AUROC |
"""
