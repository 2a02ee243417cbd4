"""The values each of the algorithm's choice settings takes. Kept free of torch: ``train.py``
checks a command line against them before torch loads (``cbdpi.validation``)."""

ON_REJECT = ("proportional", "best", "uniform")  # actor.on_reject
ACTOR_KINDS = ("discriminator", "vae")  # actor.kind
GREEDY_Q = ("min", "q_a")  # loss.greedy_q
ACTOR_UPDATES = ("sequential", "batched")  # schedule.actor_update
PRECISIONS = ("fp32", "bf16")  # precision
KL_REDUCTIONS = ("mean", "sum")  # vae.kl_reduction
ALGOS = ("cbdpi", "sac", "sac_zoo", "tqc", "td3", "crossq")  # algo (the config group conf/algo/)
# the section of the configuration each baseline reads its settings from
BASELINE_SECTIONS = {"sac": "sac", "sac_zoo": "sac", "tqc": "tqc", "td3": "td3", "crossq": "crossq"}
