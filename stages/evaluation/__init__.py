"""Evaluation metrics for generated motion (FID, diversity, multimodality, accuracy, R-precision, MMD).

Pure numpy/scipy in float64; every published variant is named and documented in ``docs/evaluation.md``.
"""
