"""Episode k uses seed S0 + k, so results do not depend on the number of worker processes."""

from __future__ import annotations

import json

from merge_eval.evaluation.fanout import evaluate


def test_one_and_two_workers_give_byte_identical_episode_lists() -> None:
    # The random policy is the hard case: its generator must be re-seeded per episode, or the
    # actions would depend on which worker ran which episodes before.
    one = evaluate("random", "random", episodes=4, seed=7, workers=1, progress=False)
    two = evaluate("random", "random", episodes=4, seed=7, workers=2, progress=False)
    assert json.dumps(one["episodes"]) == json.dumps(two["episodes"])
    assert [e["seed"] for e in one["episodes"]] == [7, 8, 9, 10]
    assert json.dumps(one["summary"]) == json.dumps(two["summary"])
    assert two["timing"]["summary"]["workers"] == 2


def test_mpc_is_worker_count_independent_too() -> None:
    # The MPC warm-starts from its previous plan: that state must be reset per episode, and no
    # wall-clock budget may change a solve (the default config has none).
    one = evaluate("mpc", "random", episodes=3, seed=3, workers=1, progress=False)
    two = evaluate("mpc", "random", episodes=3, seed=3, workers=2, progress=False)
    assert json.dumps(one["episodes"]) == json.dumps(two["episodes"])


def test_result_layout_and_timing_section() -> None:
    res = evaluate("rule", "paper-1", episodes=2, seed=0, workers=1, progress=False)
    assert {"policy", "scenario", "episodes", "summary"} <= set(res)
    ep = res["episodes"][0]
    for field in ("success", "collision", "min_eta", "targets_ahead_at_merge",
                  "input_bound_violations", "final_speed_mps", "offroad", "timeout",
                  "min_distance_m", "max_collision_probability", "time_to_goal_s",
                  "rms_lateral_offset_m", "max_lateral_accel_mps2", "comfort_violation_s",
                  "score", "score_terms", "comfortable", "comfort_terms", "speeding_s",
                  "max_overspeed_mps", "min_ttc_s", "pet_s", "max_drac_mps2", "rss_violation_s",
                  "max_tyre_utilisation"):
        assert field in ep
    means = res["summary"]["means"]
    for field in ("score", "score_terms.progress", "comfort_terms.max_lon_accel", "pet_s"):
        assert means[field]["n"] == 2 and means[field]["ci95"] is not None
    assert "comfortable" in res["summary"]["rates"]
    # Measurements live apart from the deterministic episode list.
    assert "solve_time_ms" not in ep
    t_ep = res["timing"]["episodes"][0]
    assert set(t_ep["solve_time_ms"]) == {"median", "p95", "max"}
    t = res["timing"]["summary"]
    assert t["policy_compute_s"] > 0 and t["wall_s"] > 0
    assert 0.0 <= t["overhead_fraction"] <= 1.0
    assert 0.0 < t["metrics_s"] and 0.0 < t["metrics_fraction"] < 1.0
    assert res["summary"]["rates"]["success"]["rate"] == 1.0
    lo, hi = res["summary"]["rates"]["collision"]["ci95"]
    assert lo == 0.0 and 0.0 < hi < 1.0


def test_interrupting_a_pool_stops_its_workers() -> None:
    import multiprocessing
    import time

    import pytest

    from merge_eval.evaluation.backends import TaskSpec
    from merge_eval.evaluation.backends.local import LocalBackend

    def collect(record: dict) -> None:
        raise KeyboardInterrupt  # as if Ctrl-C arrived while the first result came in

    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        LocalBackend().run(TaskSpec("rule", "random"), list(range(200)), 2, collect)
    time.sleep(0.5)
    assert not [p for p in multiprocessing.active_children() if p.is_alive()]
    assert time.perf_counter() - t0 < 60  # did not run the other 199 episodes


def test_a_killed_local_worker_is_a_clear_error_not_a_shorter_list() -> None:
    import os
    import signal

    import pytest

    from merge_eval.evaluation.backends import TaskSpec, WorkerLost
    from merge_eval.evaluation.backends.local import LocalBackend

    killed: list[int] = []

    def kill_one(record: dict) -> None:
        if not killed:  # the worker that ran the first episode, while others are queued
            pid = int(record["_worker"].split(":")[1])
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    with pytest.raises(WorkerLost, match=r"worker process died .* no result written"):
        LocalBackend().run(TaskSpec("rule", "random"), list(range(40)), 2, kill_one)
