"""Benchmarks (``merge-env benchmark env|mpc|backends``): each prints JSON; docs/benchmarks.md."""
