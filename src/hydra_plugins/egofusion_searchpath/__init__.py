"""Adds ``sweeps/`` to the config search path of egofusion's apps, so that
``python train.py +study=optimizer`` finds ``sweeps/study/optimizer.yaml`` from any folder."""
