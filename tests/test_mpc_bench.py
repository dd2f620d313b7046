"""merge_eval.bench_mpc: the benchmark's JSON contract (set-up subprocesses stubbed: they
compile from scratch and take a minute; `merge-env benchmark mpc` runs them for real)."""

from __future__ import annotations

import pytest

from merge_eval import bench_mpc


def test_benchmark_reports_the_issue_fields(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []
    monkeypatch.setattr(bench_mpc, "_setup_time", lambda config, cache: calls.append(cache)
                        or (1.0, 0.5))
    monkeypatch.setattr(bench_mpc, "_run_python", lambda code, cache: "")
    monkeypatch.setattr(bench_mpc, "SCENARIOS", ("paper-1",))
    out = bench_mpc.run_mpc_benchmark()
    for key in ("solves", "median_ms", "p95_ms", "max_ms", "setup_s", "iterations_median"):
        assert key in out
    assert out["solves"] > 50  # one 0.1 s step per solve over the whole episode
    assert 0 < out["median_ms"] <= out["p95_ms"] <= out["max_ms"]
    assert out["setup_s"] == 1.0 and out["setup_cpu_s"] == 0.5
    assert len(calls) == 3  # cold, cached, and cold after the env has run
    assert out["scenarios"]["paper-1"]["success"]
