"""The shared constant-velocity Kalman filter (merge_env/perception.py, docs/failsafe.md):
association when observation slots reorder, gating, dropouts bridged by prediction, and the
covariance's consistency with the simulated targets."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from obs_helpers import observation_with_targets as _obs

import merge_env  # noqa: F401  (registers the env ids)
from merge_env.perception import CHI2_4DOF_9999, TargetTracker, TrackerConfig
from merge_env.traffic import T_HEADING, T_VMEAN, T_X, T_Y


def test_process_noise_is_the_papers_q_rotated_to_the_lane():
    tracker = TargetTracker()
    q0 = tracker.process_noise(0.0)
    assert q0[0, 0] == pytest.approx(3.0 * 0.01) and q0[1, 1] == pytest.approx(0.707 * 0.01)
    assert q0[0, 1] == pytest.approx(0.0)
    q90 = tracker.process_noise(0.5 * math.pi)  # a lane heading north: axes swap
    assert q90[0, 0] == pytest.approx(0.707 * 0.01) and q90[1, 1] == pytest.approx(3.0 * 0.01)
    q45 = tracker.process_noise(0.25 * math.pi)
    assert q45[0, 1] == pytest.approx(0.5 * (3.0 - 0.707) * 0.01)


def test_tracks_follow_targets_when_their_slots_swap():
    """Slots are sorted by distance to the ego: two targets that cross in distance swap slots;
    the tracks (ids) must stay with the targets, not with the slots."""
    tracker = TargetTracker()
    tracker.reset()
    # a overtakes b in the next lane
    a, b = np.array([-40.0, 10.0, 20.0, 0.0]), np.array([-25.0, 7.0, 8.0, 0.0])
    ids = None
    first_slot = []
    for step in range(40):
        ta = a + step * 0.1 * np.array([a[2], 0, 0, 0])
        tb = b + step * 0.1 * np.array([b[2], 0, 0, 0])
        # nearest to the ego at the origin first, as the env fills the slots
        order = sorted([tuple(ta), tuple(tb)], key=lambda t: math.hypot(t[0], t[1]))
        first_slot.append(order[0][2])
        tracks = tracker.update(_obs(order))
        assert len(tracks) == 2
        by_speed = {round(float(t.mean[2])): t.id for t in tracks}
        if ids is None:
            ids = by_speed
        assert by_speed == ids, f"step {step}: a track jumped to the other target"
    assert first_slot[0] == 8.0 and 20.0 in first_slot  # the slots did swap


def test_gate_rejects_a_far_measurement_and_starts_a_new_track():
    tracker = TargetTracker()
    tracker.update(_obs([(-30.0, 7.0, 15.0, 0.0)]))
    track = tracker.tracks[0]
    # predicted at x = -28.5; a measurement 5 m off is far outside the 99.9 % gate
    tracker.update(_obs([(-23.5, 7.0, 15.0, 0.0)]))
    assert len(tracker.tracks) == 2
    assert not tracker.tracks[0].measured and tracker.tracks[0].id == track.id
    z = np.array([-23.5, 7.0, 15.0, 0.0])
    tr_old = TargetTracker()
    tr_old.update(_obs([(-30.0, 7.0, 15.0, 0.0)]))
    tr_old._predict()
    assert tr_old.mahalanobis(tr_old.tracks[0], z) > CHI2_4DOF_9999


def test_dropout_is_bridged_by_prediction_with_growing_covariance_then_dropped():
    cfg = TrackerConfig(max_coast=1.0)
    tracker = TargetTracker(cfg)
    x0 = -30.0
    for k in range(5):  # measured
        tracker.update(_obs([(x0 + 1.5 * k, 7.0, 15.0, 0.0)]))
    tid = tracker.tracks[0].id
    var = [tracker.tracks[0].cov[0, 0]]
    for k in range(5, 10):  # 0.5 s missed
        tracks = tracker.update(_obs([]))
        assert len(tracks) == 1 and tracks[0].id == tid and not tracks[0].measured
        assert tracks[0].mean[0] == pytest.approx(x0 + 1.5 * k, abs=0.05)  # prediction
        var.append(tracks[0].cov[0, 0])
    assert np.all(np.diff(var) > 0)  # covariance grows while coasting
    tracks = tracker.update(_obs([(x0 + 1.5 * 10, 7.0, 15.0, 0.0)]))  # back: same id
    assert len(tracks) == 1 and tracks[0].id == tid and tracks[0].measured
    assert tracks[0].cov[0, 0] < var[-1]
    for _ in range(10):  # 1.0 s missed: still kept
        tracker.update(_obs([]))
    assert len(tracker.tracks) == 1
    tracker.update(_obs([]))  # 1.1 s: beyond max_coast
    assert tracker.tracks == []


def test_reset_clears_tracks_and_ids():
    tracker = TargetTracker()
    tracker.update(_obs([(-30.0, 7.0, 15.0, 0.0)]))
    tracker.reset()
    assert tracker.tracks == []
    tracker.update(_obs([(-10.0, 7.0, 15.0, 0.0)]))
    assert tracker.tracks[0].id == 0 and tracker.tracks[0].mean[0] == pytest.approx(-10.0)


def test_bad_observation_is_an_error_naming_obs():
    with pytest.raises(ValueError, match="obs"):
        TargetTracker().update(np.zeros(7))
    with pytest.raises(ValueError, match="max_coast"):
        TrackerConfig(max_coast=-1.0)


@pytest.mark.parametrize("noise", [(0.0, 0.0, 0.0), (0.5, 0.5, 0.2)])
def test_filter_on_the_env_is_consistent_and_keeps_ids(noise):
    """RightTurn-v1 `random` with and without sensor noise and 20 % dropouts: every target
    keeps one established track id (3+ measurements), the mean-speed error is inside 3 sigma
    of the estimate, and the position error inside 3 sigma (99.7 % per axis) in at least 97 %
    of the track-steps (a consistent covariance)."""
    pos, vel, drop = noise
    env = gym.make("merge_env/RightTurn-v1", scenario="random",
                   env_config={"sensors": {"position_noise": pos, "velocity_noise": vel,
                                           "dropout": drop}})
    inner = env.unwrapped
    tracker = TargetTracker(TrackerConfig.from_env(inner.config, inner.scenario.traffic))
    inside, total = 0, 0
    for seed in range(3):
        obs, _ = env.reset(seed=100 + seed)
        tracker.reset()
        ids_of: dict[int, set[int]] = {}  # true target index -> ids of its established tracks
        for _ in range(150):
            tracks = tracker.update(obs)
            truth = inner.target_states
            for tr in tracks:
                if tr.hits < 3 or tr.coast > 0.5:
                    continue
                d = np.hypot(truth[:, T_X] - tr.mean[0], truth[:, T_Y] - tr.mean[1])
                j = int(np.argmin(d))
                ids_of.setdefault(j, set()).add(tr.id)
                ex = truth[j, T_X] - tr.mean[0]
                ey = truth[j, T_Y] - tr.mean[1]
                total += 2
                inside += int(abs(ex) <= 3.0 * math.sqrt(tr.cov[0, 0]))
                inside += int(abs(ey) <= 3.0 * math.sqrt(tr.cov[1, 1]))
                v_true = truth[j, T_VMEAN] * math.cos(truth[j, T_HEADING])
                assert abs(tr.mean[2] - v_true) < 3.0 * math.sqrt(tr.cov[2, 2]) + 0.05
            # the ego brakes and waits on road zeta while the stream passes within range
            obs, _, term, trunc, _ = env.step(np.array([-0.5, 0.0], dtype=np.float32))
            if term or trunc:
                break
        assert all(len(ids) == 1 for ids in ids_of.values()), ids_of
    env.close()
    assert total > 200
    assert inside / total >= 0.97, inside / total
