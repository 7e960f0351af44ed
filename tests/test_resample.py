"""Linear frame-rate conversion."""

from __future__ import annotations

import numpy as np
import pytest

from stages.body.resample import resample_linear, resample_times


def test_integer_ratio_equals_taking_every_kth_frame():
    x = np.random.default_rng(0).normal(size=(121, 22, 3))
    np.testing.assert_allclose(resample_linear(x, 120.0, 20.0), x[::6], atol=1e-12)


def test_linear_motion_is_reproduced_exactly_at_any_rate():
    t = np.arange(251) / 250.0
    x = np.stack([t * 2.0, -t, t + 1.0], axis=-1)[:, None, :]  # (T, 1, 3), linear in time
    out = resample_linear(x, 250.0, 20.0)
    assert out.shape[0] == 21  # 1 s at exactly 20 fps
    np.testing.assert_allclose(out[:, 0, 0], np.arange(21) / 20.0 * 2.0, atol=1e-12)


def test_times_stay_inside_the_clip_and_errors_are_clear():
    t = resample_times(100, 59.9999885559082, 20.0)
    assert t[0] == 0 and t[-1] <= 99 and len(t) == 34
    with pytest.raises(ValueError, match="no frames"):
        resample_times(0, 30, 20)
    with pytest.raises(ValueError, match="positive"):
        resample_times(10, 0, 20)
