"""Helpers imported by some toy stages (editing them must rerun only those)."""

import numpy as np


def scale_values(values, factor):
    return (values * factor).astype(np.float64)
