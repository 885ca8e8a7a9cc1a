"""Label sources (sal_lite.model.sources): the memoised source serves each scan its own prediction."""
from types import SimpleNamespace

import numpy as np

from sal_lite.model.sources import cached


def test_cached_source_tells_apart_scans_with_the_same_id():
    """Two sequences both have a scan 000000: the cache must not hand one's prediction to the other."""
    calls = []

    def fn(frame):
        calls.append(frame.scan_id)
        return np.ones(len(frame.points), np.int64), np.zeros((1, 4), np.float32)
    src = cached(fn)
    a = SimpleNamespace(scan_id="000000", points=np.zeros((5, 4), np.float32))
    b = SimpleNamespace(scan_id="000000", points=np.ones((7, 4), np.float32))
    c = SimpleNamespace(scan_id="000000", points=np.full((5, 4), 2, np.float32))   # same size as a, other points
    assert len(src(a)[0]) == 5 and len(src(b)[0]) == 7 and len(src(c)[0]) == 5
    assert len(calls) == 3
    src(a), src(b)                                          # the same scans again: served from the cache
    assert len(calls) == 3
