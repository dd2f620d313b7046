"""Policies for merge_env. Every agent honours SB3's ``predict`` contract (merge_agents.base).

This directory installs as ``merge_agents`` (pyproject.toml's package-dir; docs/packaging.md):
a top-level ``agents`` would collide with other distributions that install one.
"""

if __name__ == "agents":  # imported by its directory name, from the repository's root
    raise ImportError("the repository's agents/ directory is the package 'merge_agents': "
                      "`import merge_agents` (pip install -e . maps it)")
