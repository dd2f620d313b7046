"""merge_eval.media.plots.snapshot_indices: the telling moments, and no two snapshots of nearly the
same scene (paper-2's figure had t = 1.1 s and 1.2 s side by side)."""

from __future__ import annotations

import numpy as np

from merge_env import geometry as geo
from merge_eval.evaluation.episode import Trace
from merge_eval.media.plots import snapshot_indices


def _trace(n: int, min_eta_at: int, merge_at: int) -> Trace:
    tr = Trace()
    for i in range(n):
        tr.time.append(0.1 * (i + 1))
        tr.eta.append(np.array([0.2 if i == min_eta_at else 2.0]))
        tr.region.append(geo.REGION_TARGET_ROAD if i >= merge_at else geo.REGION_APPROACH)
    return tr


def test_snapshots_keep_the_telling_moments_and_spread_the_rest():
    tr = _trace(79, min_eta_at=51, merge_at=44)
    idx = snapshot_indices(tr)
    assert len(idx) == 6 and idx == sorted(set(idx))
    assert {10, 44, 51, 78} <= set(idx)  # start, merge, closest approach, end
    assert min(np.diff(idx)) >= 7  # no near-duplicates (the old filler picked 10 and 11)


def test_short_episode_gives_every_step_at_most():
    tr = _trace(4, min_eta_at=2, merge_at=3)
    assert snapshot_indices(tr) == [0, 1, 2, 3]
