"""Trainers of the learned models (need torch). They read the simulated datasets of
:mod:`lrbo_lib.sim` and write :mod:`lrbo_lib.models` checkpoints; nothing at inference
imports this package. ``figures`` draws the training curves."""
