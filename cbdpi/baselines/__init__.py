"""Baselines run through the same pipeline as Continuous BDPI (``algo=sac``)."""
