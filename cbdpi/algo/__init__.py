"""Continuous BDPI's maths: the networks, the equations, Algorithm 1 (``updater``) and its plain
per-critic ``reference``. docs/algorithm.md maps each paper equation to its code here."""
