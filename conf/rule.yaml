# The rule for a new env: the settings of CBDPI derived from what a short probe of the env measures
# (cbdpi/probe.py) or fixed by the hyper-parameter studies, read by cbdpi/rule.py. Each setting
# here is ${rule:<setting>} in conf/config.yaml; an env file or the command line that gives it wins.
# Once the studies are complete, the file is written by the procedure of docs/rule.md:
#   python -m cbdpi.rule_derivation docs/runs/studies/cbdpi_<env> ... --write conf/rule.yaml
# and `studies` names the exports it follows from; conf/config.yaml then defers to the rule for each
# setting here and only those, and conf/experiment/paper.yaml gives each (`python -m
# cbdpi.rule_derivation --write` names what they lack). An entry's kind:
#   probe:    the coefficient `value` in the unit `unit` (cbdpi/rule.py's PROBE_UNITS) times the
#             env's fact, to 2 significant digits, held within `bounds` (an integer if `integer`)
#   constant, cost: the value itself, on every env
studies: []   # the rho entry below predates the procedure: docs/rule.md gives its evidence
settings:
  loss.rho:
    kind: probe
    value: 2.5
    unit: loss.rho / reward spread
    bounds: [4.0, .inf]   # at least the paper's 4 (4.2)
    integer: false
    why: >-
      the dueling head's advantage range (3.2.2): 2.5 x the spread (p95 - p5) of the per-step
      rewards of random play, the episodes' last steps left out, and at least the paper's 4
