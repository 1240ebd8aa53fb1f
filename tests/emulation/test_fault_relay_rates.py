"""The fault relay's rates: each byte corrupted, dropped or doubled with the probability asked, never two of them.

The three fates are disjoint bands of one uniform draw, so over N bytes each count is binomial
with the rate given; a band that overlapped another (or was shifted) moves a count by far more
than the five standard deviations allowed here.
"""

import math
import random

import pytest

from ballplate.emulation.fault_relay import Faults, _Direction

N = 200_000


def _within(count: int, p: float, n: int = N, sds: float = 5.0) -> bool:
    return abs(count - n * p) <= sds * math.sqrt(n * p * (1 - p))


@pytest.mark.parametrize("corrupt, drop, duplicate", [(0.1, 0.2, 0.05), (0.3, 0.1, 0.0), (0.0, 0.25, 0.2),
                                                      (0.05, 0.0, 0.3)])
def test_each_fate_has_its_own_rate(corrupt, drop, duplicate):
    way = _Direction(Faults(corrupt=corrupt, drop=drop, duplicate=duplicate), random.Random(7))
    out = way.apply(bytes([0x55]) * N)
    s = way.stats
    assert _within(s.dropped, drop) and _within(s.duplicated, duplicate)
    assert _within(s.corrupted, corrupt * 255 / 256)  # a random byte equal to the old one is no corruption
    assert len(out) == N - s.dropped + s.duplicated
    assert sum(b != 0x55 for b in out) == s.corrupted


def test_a_clean_direction_passes_bytes_untouched():
    way = _Direction(Faults(), random.Random(7))
    data = bytes(range(256)) * 10
    assert way.apply(data) == data
    assert (way.stats.corrupted, way.stats.dropped, way.stats.duplicated) == (0, 0, 0)
