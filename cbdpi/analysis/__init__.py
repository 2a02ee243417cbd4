"""The analysis of finished, stopped or in-flight runs, apart from training: ``pip install -e
".[analysis]"`` brings what it needs (pandas, rliable, matplotlib), which a training run never
imports. ``cbdpi.analysis.runs`` reads run directories back, ``cbdpi.analysis.report`` makes the
statistics, tables and figures (``python -m cbdpi.analysis``)."""
