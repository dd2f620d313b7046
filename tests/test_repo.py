"""Repository contracts: CI runs the README's test command and the installed wheel; the CLI
explains itself; generated output stays out of git."""

from __future__ import annotations

import ast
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
    assert set(helps) == {"benchmark", "evaluate", "compare", "demo", "train", "sweep",
                          "robustness", "paper-check", "merge-window"}
    for name, text in helps.items():
        assert text and text.endswith(".") and len(text.split()) >= 6, (name, text)


def test_generated_output_is_ignored_by_git() -> None:
    ignored = (ROOT / ".gitignore").read_text(encoding="utf-8").split()
    for entry in ("out/", "demo-out/", "runs/", "build/"):
        assert entry in ignored, entry


def test_env_ids_are_spelled_only_in_registration() -> None:
    spelled = []
    for package in ("merge_env", "agents", "merge_eval"):
        for path in (ROOT / package).rglob("*.py"):
            if path.name == "registration.py":
                continue
            tree = ast.parse(path.read_text(encoding="utf-8"))
            docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                          if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef))
                          and n.body and isinstance(n.body[0], ast.Expr)}
            literals = [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant)
                        and isinstance(n.value, str) and id(n) not in docstrings]
            # an id as a literal, or inside a code snippet run in a subprocess
            if any(s.startswith("merge_env/RightTurn-v") or 'make("merge_env/' in s
                   for s in literals):
                spelled.append(str(path.relative_to(ROOT)))
    assert not spelled, f"import the id from merge_env.registration instead: {spelled}"


def test_range_validators_have_one_owner() -> None:
    import merge_agents.mpc.config as mpc_config
    import merge_env.config as env_config
    import merge_eval.training.config as training
    from merge_env import validation

    assert env_config._finite is validation.finite and env_config._require is validation.require
    assert mpc_config._check is validation.finite and mpc_config._check_int is validation.integer
    assert training._num_in is validation.finite and training._int_in is validation.integer


def test_scene_shapes_have_one_owner() -> None:
    import gymnasium as gym
    import numpy as np

    from merge_env.registration import RIGHT_TURN_V0
    from merge_env.scene import scene_shapes

    for path in ("merge_env/rendering.py", "merge_eval/media/plots.py"):
        text = (ROOT / path).read_text(encoding="utf-8")
        assert "scene_shapes" in text and "safe_axes" not in text, path
        assert "predict_gaussian" not in text, path
    env = gym.make(RIGHT_TURN_V0, scenario="paper-1")
    env.reset(seed=0)
    base = env.unwrapped
    for _ in range(100):  # until a target is within the sensing radius
        scene = scene_shapes(base.ego_state, base.target_states, base.scenario.traffic,
                             base.config)
        if any(t.sensed for t in scene.targets):
            break
        env.step(np.zeros(2, dtype=np.float32))
    assert len(scene.targets) == base.target_states.shape[0] and not scene.collided
    sensed = [t for t in scene.targets if t.sensed]
    assert sensed and all(t.safe_region is not None and t.uncertainty for t in sensed)
    assert all(np.all(np.isfinite(t.box)) for t in scene.targets)
    env.close()


def test_code_cites_docs_model_not_a_missing_spec() -> None:
    model = (ROOT / "docs" / "model.md").read_text(encoding="utf-8")
    sections = set(re.findall(r"^## §(\d+) ", model, re.M))
    assert sections == {str(i) for i in range(1, 9)}, sections
    for package in ("merge_env", "agents", "merge_eval"):
        for path in (ROOT / package).rglob("*.py"):
            text = path.read_text(encoding="utf-8")
            assert "SPEC" not in text, path
            for ref in re.findall(r"docs/model\.md §(\d+)", text):
                assert ref in sections, (path, ref)


def test_command_modules_do_not_import_the_cli_and_nobody_writes_env_overlay() -> None:
    commands = list((ROOT / "merge_eval" / "cli" / "commands").glob("*.py"))
    assert len(commands) >= 6
    for path in commands:
        assert "from merge_eval.cli import" not in path.read_text(encoding="utf-8"), path
    for package in ("agents", "merge_eval"):
        for path in (ROOT / package).rglob("*.py"):
            assert not re.search(r"\.overlay\s*=", path.read_text(encoding="utf-8")), path


def test_set_overlay_is_what_the_renderer_draws() -> None:
    import gymnasium as gym
    import numpy as np

    from merge_env.registration import RIGHT_TURN_V0

    env = gym.make(RIGHT_TURN_V0, scenario="paper-1", render_mode="rgb_array")
    env.reset(seed=0)
    plain = env.render()
    ego = env.unwrapped.ego_state
    env.unwrapped.set_overlay({"plan": np.array([[ego[3], ego[4]], [ego[3] + 3, ego[4] + 8]])})
    with_plan = env.render()
    env.unwrapped.set_overlay(None)
    assert not np.array_equal(plain, with_plan) and np.array_equal(plain, env.render())
    env.close()


# merge_eval's layers, lowest first: a module may import its own layer and those below it,
# never one above (so there is no import circle between layers and no upward arrow).
_LAYERS = (
    ("merge_eval.io",),
    ("merge_eval.evaluation.episode", "merge_eval.evaluation.stats",
     "merge_eval.evaluation.report"),
    ("merge_eval.evaluation.runner",),
    ("merge_eval.evaluation.backends",),
    ("merge_eval.evaluation.fanout", "merge_eval.evaluation"),
    ("merge_eval.media", "merge_eval.training"),
    ("merge_eval.studies", "merge_eval.bench"),
    ("merge_eval.cli",),
)


def _layer_of(module: str) -> int | None:
    best: tuple[int, int] | None = None  # (length of the matching prefix, layer)
    for rank, prefixes in enumerate(_LAYERS):
        for prefix in prefixes:
            if module == prefix or module.startswith(prefix + "."):
                if best is None or len(prefix) > best[0]:
                    best = (len(prefix), rank)
    return None if best is None else best[1]


def _merge_eval_imports(path: Path) -> set[str]:
    """Every merge_eval module ``path`` imports, at the top or inside a function."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            found.update(n for n in names if n.startswith("merge_eval"))
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith("merge_eval"))
    return found


def test_merge_eval_imports_only_downwards() -> None:
    upward = []
    for path in (ROOT / "merge_eval").rglob("*.py"):
        rel = path.relative_to(ROOT).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        module = ".".join(parts)
        if module == "merge_eval":
            continue
        mine = _layer_of(module)
        assert mine is not None, f"{module}: not in a layer of tests/test_repo.py's _LAYERS"
        for target in _merge_eval_imports(path):
            theirs = _layer_of(target)
            if theirs is not None and theirs > mine:
                upward.append(f"{module} -> {target}")
    assert not upward, upward


def test_merge_eval_is_a_map_of_its_jobs() -> None:
    top = sorted(p.name for p in (ROOT / "merge_eval").iterdir()
                 if p.name != "__pycache__" and not p.name.startswith("."))
    assert top == ["__init__.py", "bench", "cli", "evaluation", "io.py", "media", "studies",
                   "training"], top
