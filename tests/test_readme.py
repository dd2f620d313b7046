"""The README's Python examples run as written."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _python_block(first_line: str) -> str:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = [b for b in re.findall(r"```python\n(.+?)```", readme, re.S)
              if b.startswith(first_line)]
    assert len(blocks) == 1, f"README has {len(blocks)} python blocks starting {first_line!r}"
    return blocks[0]


def test_own_policy_example_runs_and_its_policy_drives(capsys) -> None:
    code = _python_block("# your own policy")
    assert len(code.strip().splitlines()) <= 30  # an example, not a program
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)  # noqa: S102
    mine, rule = namespace["mine"], namespace["rule"]
    assert mine["episodes"] == rule["episodes"] == 3
    # On the empty road the lane keeper reaches the goal, as the rule baseline does.
    assert mine["rates"]["success"]["rate"] == rule["rates"]["success"]["rate"] == 1.0
    assert capsys.readouterr().out.startswith("1.0 1.0 ")


def test_environment_example_runs() -> None:
    exec(compile(_python_block("import gymnasium as gym"), "README.md", "exec"), {})  # noqa: S102


def test_batched_env_example_runs() -> None:
    namespace: dict = {}
    exec(compile(_python_block("# the batched env"), "README.md", "exec"), namespace)  # noqa: S102
    assert namespace["obs"].shape == (256, 81) and namespace["reward"].shape == (256,)
