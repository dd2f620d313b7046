"""merge_eval.bench.mpc: the benchmark's JSON contract (set-up subprocesses stubbed: they
compile from scratch and take a minute; `merge-env benchmark mpc` runs them for real)."""

from __future__ import annotations

import pytest

from merge_eval.bench import mpc as bench_mpc


def test_benchmark_reports_the_issue_fields(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []
    monkeypatch.setattr(bench_mpc, "_setup_time", lambda config, cache: calls.append(cache)
                        or (1.0, 0.5))
    monkeypatch.setattr(bench_mpc, "_run_python", lambda code, cache: "")
    monkeypatch.setattr(bench_mpc, "SCENARIOS", ("paper-1",))
    out = bench_mpc.run_mpc_benchmark(solvers=["newton", "bfgs"])
    figures = ("solves", "median_ms", "p95_ms", "p99_ms", "max_ms", "iterations_median",
               "iterations_p95", "converged_fraction")
    for key in (*figures, "setup_s"):
        assert key in out
    assert out["solver"] == "newton"
    assert out["solves"] > 50  # one 0.1 s step per solve over the whole episode
    assert 0 < out["median_ms"] <= out["p95_ms"] <= out["p99_ms"] <= out["max_ms"]
    assert 0.0 <= out["converged_fraction"] <= 1.0
    assert out["iterations_median"] <= out["iterations_p95"] <= out["iterations_max"]
    assert out["setup_s"] == 1.0 and out["setup_cpu_s"] == 0.5
    assert len(calls) == 3  # cold, cached, and cold after the env has run
    assert out["scenarios"]["paper-1"]["success"]
    # The same closed-loop problems replayed with both solvers, side by side.
    replay = out["replay"]
    assert replay["problems"] == out["solves"]
    assert set(replay["solvers"]) == {"newton", "bfgs"}
    for fig in replay["solvers"].values():
        for key in (*figures, "cost_excess_median", "cost_excess_p95"):
            assert key in fig
        assert fig["solves"] == out["solves"] and fig["cost_excess_median"] >= 0.0
    assert replay["median_ratio"]["bfgs_over_newton"] > 0
    # Replaying the newton solves with newton repeats them: same iterations and convergence.
    assert replay["solvers"]["newton"]["converged_fraction"] == out["converged_fraction"]
    assert replay["solvers"]["newton"]["iterations_median"] == out["iterations_median"]


def test_cli_rejects_an_unknown_solver(capsys: pytest.CaptureFixture[str]) -> None:
    from merge_eval.cli import main

    assert main(["benchmark", "mpc", "--solvers", "newton,fmincon"]) == 2
    assert "--solvers must be a comma-separated list of" in capsys.readouterr().err
