"""Feature extractors that turn canonical joint clips into model inputs (HumanML3D 263-d, ...)."""
