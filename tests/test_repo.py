"""Repository contracts: CI runs the README's test command and the installed wheel; the CLI
explains itself; generated output stays out of git."""

from __future__ import annotations

import re
from pathlib import Path

from merge_eval.cli import build_parser

ROOT = Path(__file__).resolve().parent.parent


def _readme_test_command() -> str:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    block = re.search(r"```bash\n# the tests\n(.+?)\n```", readme, re.S)
    assert block, "README has no '# the tests' block"
    return block.group(1).strip()


def test_ci_runs_the_readme_test_command_verbatim() -> None:
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert _readme_test_command() in ci


def test_ci_installs_the_wheel_and_runs_it_outside_the_repository() -> None:
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    for needle in ("pip\" wheel --no-deps", '"${WHEEL}[rl]"', 'cd "$WORK"', "gym.make(",
                   "evaluate --policy mpc --scenario paper-1 --episodes 1",
                   "evaluate --policy ppo --scenario paper-1 --episodes 1"):
        assert needle in ci, needle


def test_help_says_what_every_subcommand_is_for() -> None:
    parser = build_parser()
    (sub,) = [a for a in parser._actions if a.dest == "command"]
    helps = {c.dest: c.help for c in sub._choices_actions}
    assert set(helps) == {"benchmark", "evaluate", "compare", "demo", "train"}
    for name, text in helps.items():
        assert text and text.endswith(".") and len(text.split()) >= 6, (name, text)


def test_generated_output_is_ignored_by_git() -> None:
    ignored = (ROOT / ".gitignore").read_text(encoding="utf-8").split()
    for entry in ("out/", "demo-out/", "runs/", "build/"):
        assert entry in ignored, entry
