"""Stage modules: the stages of the DAGs (``@stage`` / ``@family`` declarations), each a thin
wrapper over a domain library (``stages/xpose``, ``stages/features``, ``stages/shards``,
``stages/training``, ``stages/evaluation``, ``stages/preview``). Canonical records of the raw
datasets are the dataset modules' (``stages/datasets``). One module per concern, because a stage's
code digest covers its whole module: editing the T2M-GPT stages retrains no UM-CVAE."""
