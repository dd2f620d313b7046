"""Repository contracts: CI runs the README's test command and the installed wheel; the CLI
explains itself; generated output stays out of git."""

from __future__ import annotations

import ast
import functools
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
    assert sections == {str(i) for i in range(1, 10)}, sections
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


# --------------------------------------------------------------------------- one owner each


@functools.cache
def _sources(*packages: str) -> dict[str, str]:
    return {str(p.relative_to(ROOT)): p.read_text(encoding="utf-8")
            for package in packages for p in (ROOT / package).rglob("*.py")}


@functools.cache
def _module_body(path: str) -> list[ast.stmt]:
    return ast.parse((ROOT / path).read_text(encoding="utf-8")).body


def _defined_in(name: str, *packages: str) -> list[str]:
    """The files that define ``name`` (a function, class or module-level assignment)."""
    where = []
    for path in _sources(*packages):
        for node in _module_body(path):
            names = ([t.id for t in node.targets if isinstance(t, ast.Name)]
                     if isinstance(node, ast.Assign) else
                     [node.name] if isinstance(node, (ast.FunctionDef, ast.ClassDef)) else [])
            if name in names:
                where.append(path)
    return sorted(where)


def test_roadmap_and_scoring_defaults_are_envconfigs() -> None:
    import dataclasses

    from merge_env.config import EnvConfig, Scenario
    from merge_env.road_map import RoadMap
    from merge_env.scoring import ScoringParams

    env, scenario = EnvConfig(), Scenario()
    assert RoadMap() == RoadMap.from_env_config(env)
    assert ScoringParams() == ScoringParams.from_env_config(env, scenario)
    # and each default is a field default, not a number typed twice
    for cls in (RoadMap, ScoringParams):
        text = (ROOT / "merge_env" / f"{'road_map' if cls is RoadMap else 'scoring'}.py"
                ).read_text(encoding="utf-8")
        for f in dataclasses.fields(cls):
            if f.name != "lane_width":
                assert re.search(rf"\b{f.name}: \w+ = _(ENV|SCENARIO)\.", text), (cls, f.name)


def test_the_goals_route_coordinate_has_one_owner() -> None:
    from merge_env import geometry as geo
    from merge_env.config import EnvConfig
    from merge_env.road_map import RoadMap
    from merge_env.scoring import ScoringParams

    cfg = EnvConfig(x_goal=60.0)
    assert cfg.s_goal == geo.goal_route_s(60.0) == RoadMap(x_goal=60.0).s_goal
    assert ScoringParams().s_goal == EnvConfig().s_goal
    for path, text in _sources("merge_env", "agents", "merge_eval", "tests").items():
        if path not in ("merge_env/geometry.py", "tests/test_repo.py"):
            assert "ARC_LENGTH + (" not in text and "ARC_LENGTH + 36" not in text, path
            assert "45.0 - s" not in text, path


def test_ego_in_lane_and_drac_have_one_definition() -> None:
    for path, text in _sources("merge_env", "agents", "merge_eval").items():
        if path != "merge_env/geometry.py":
            assert "- geo.GAMMA_Y) < geo.LANE_WIDTH" not in text, path
        if path != "merge_env/surrogate_safety.py":
            assert not re.search(r"\) \*\* 2 / \(2\.0 \* gap\)", text), path
    assert _defined_in("drac", "merge_env", "merge_eval") == ["merge_env/surrogate_safety.py"]


def test_the_episode_record_is_the_runners_fields_then_the_scores() -> None:
    import gymnasium as gym

    from merge_agents.registry import make_policy
    from merge_env.registration import RIGHT_TURN_V0
    from merge_env.road_map import RoadMap
    from merge_env.scoring import METRIC_FIELDS
    from merge_eval.evaluation.episode import (
        EPISODE_FIELDS,
        RUN_FIELDS,
        SHIELD_FIELDS,
        run_episode,
    )

    env = gym.make(RIGHT_TURN_V0, scenario="paper-1")
    policy = make_policy("idle", RoadMap.from_env_config(env.unwrapped.config))
    record, _ = run_episode(env, policy, 0)
    env.close()
    assert EPISODE_FIELDS == RUN_FIELDS + METRIC_FIELDS + SHIELD_FIELDS
    assert [k for k in record if k in EPISODE_FIELDS] == list(EPISODE_FIELDS)
    text = (ROOT / "merge_eval" / "evaluation" / "episode.py").read_text(encoding="utf-8")
    assert ".index(" not in text  # no slice of the field list glues the two halves


def test_single_definitions() -> None:
    owners = {
        "ALGOS": ["agents/rl.py"],
        "algo_class": ["agents/rl.py"],
        "normalize_stats": ["agents/rl.py"],
        "percentiles_ms": ["merge_eval/evaluation/stats.py"],
        "mpc_config_with": ["agents/mpc/config.py"],
        "mpc_config_name": ["agents/registry.py"],
        "config_file": ["merge_env/resources.py"],
        "policy_list": ["merge_eval/cli/checks.py"],
        "load_named_config": ["merge_env/config.py"],  # the policies' config loader
        "episode_journal": ["merge_eval/cli/checks.py"],
        "record_episode": [],  # dead: artifacts.episode_video records an episode's video
    }
    for name, files in owners.items():
        assert _defined_in(name, "merge_env", "agents", "merge_eval") == files, name
    for path, text in _sources("merge_env", "agents", "merge_eval", "docs").items():
        if path not in ("agents/registry.py",):
            assert 'split(":", 1)' not in text, path  # the mpc:CONFIG grammar
        if path != "merge_env/resources.py":
            assert not re.search(r'config_dir\(\) / "\w+" / f"', text), path  # NAME -> YAML
        if path != "merge_eval/evaluation/backends/local.py":
            assert "ProcessPoolExecutor" not in text, path  # pools: the backends'
        if path != "agents/rl.py":
            assert not re.search(r'"ppo": PPO\b', text), path  # the algorithm class map
        if path != "merge_env/config.py":
            assert "config not found" not in text, path  # load_named_config's message


def test_the_safety_core_owns_each_safety_concept() -> None:
    """Issue 32: one owner for each safety concept (docs/layout.md's contract table); the MPC's
    decision, the shield, the rule and PDM import them. Pinned by the definitions' names and
    by the formulas' shapes, so a second copy under another name is caught too."""
    owners = {
        # route tables and coordinates
        "route_point": ["merge_env/safety/route.py"],
        "route_table": [],
        "ego_on_route": ["merge_env/safety/route.py"],
        "stop_line_s": ["merge_env/safety/route.py"],
        "fully_in_lane_s": ["merge_env/safety/route.py"],
        # "is this target in road gamma's lane"
        "target_in_gamma_lane": ["merge_env/safety/route.py"],
        # occupancy
        "band_tables": ["merge_env/safety/occupancy.py"],
        "occupancy_interval": ["merge_env/safety/occupancy.py"],
        "lane_band": ["merge_env/safety/occupancy.py"],
        # the IDM kernel: the traffic's own
        "idm_acceleration": ["merge_env/traffic.py"],
        # rollouts, verifier, phantom, "can I still stop", the choice
        "stop_command": ["merge_env/safety/rollouts.py"],
        "clear_command": ["merge_env/safety/rollouts.py"],
        "verify_kernel": ["merge_env/safety/rollouts.py"],
        "with_phantom": ["merge_env/safety/verifier.py"],
        "_with_phantom": [],
        "can_stop": ["merge_env/safety/verifier.py"],
        "choose_failsafe": ["merge_env/safety/choice.py"],
        "broken_assumption": ["merge_env/safety/attribution.py"],
        "_failsafe_action": ["agents/mpc/policy.py"],  # a one-line call of choose_failsafe
        "_min_gap": [],
    }
    sources = _sources("merge_env", "agents", "merge_eval")

    names = {path: {n.name for n in ast.walk(ast.parse(text))
                    if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
             for path, text in sources.items()}

    def defined(name: str) -> list[str]:  # at any depth: functions, methods and classes
        return sorted(path for path, defs in names.items() if name in defs)

    for name, files in owners.items():
        assert defined(name) == files, name
    # The one pure-pursuit kernel: the bicycle's steering of a pursuit arc.
    assert defined("pursuit_steer") == [
        "agents/pdm/simulate.py", "merge_env/safety/pursuit.py"]  # PDM's calls the core's
    for path, text in sources.items():
        if path != "merge_env/safety/pursuit.py":
            assert not re.search(r"math\.atan\([\w.]*wheelbase \* kappa\)", text), path
        if path != "merge_env/traffic.py":  # the IDM's desired gap s*
            assert not re.search(r"v \* \(v - v_lead\) / \(2\.0 \* math\.sqrt", text), path
        if path != "merge_env/safety/route.py":  # in-lane tests with a tolerance of their own
            assert not re.search(r"GAMMA_Y\)? ?[<>]=? ?[\w.]*(lane_tol|LANE_Y_TOL)", text), path
            assert "lane_tolerance" not in text, path
        if not path.startswith("merge_env/safety/"):
            assert "FailSafeVerifier(" not in text or path == "merge_env/safety/verifier.py", \
                path  # built by from_env_config only
            assert "LANE_LOW_EDGE" not in text, path  # "can I still stop": can_stop
