"""Continuous BDPI's maths: the networks, the equations, Algorithm 1 (``updater``) and its plain
per-critic ``reference``, and ``build``, which makes them from the configuration.
docs/algorithm.md maps each paper equation to its code here."""
