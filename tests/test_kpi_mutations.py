"""Boundaries of tools/analysis/kpi.py that a one-character edit would move unnoticed by
tests/test_kpi_and_reference.py (the mutation round of docs/RELIABILITY.md)."""
from __future__ import annotations

import numpy as np
import pytest

from plant.model import STOP_SPEED
from tools.analysis.kpi import kpis, stop_index


def test_a_sample_exactly_at_stop_speed_is_not_the_stop():
    """The stop is the first sample strictly below STOP_SPEED: one exactly at it is still
    moving, so stopping time and distance are those of the next sample."""
    t = np.arange(5) * 0.005
    v = np.array([2.0, 1.0, STOP_SPEED, 0.5 * STOP_SPEED, 0.0])
    x = np.array([0.0, 0.01, 0.015, 0.0155, 0.0156])
    assert stop_index(v) == 3
    slip = np.zeros((5, 2))
    k = kpis(t, v, x, slip, slip, np.ones(5, dtype=bool), (0.0,))
    assert k["stopping_time_s"] == pytest.approx(t[3]) and k["stopping_distance_m"] == x[3]
