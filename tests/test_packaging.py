"""The wheel carries configs/ and the shipped models, and lookups find them from any directory."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from merge_agents.registry import check_policy_spec, policy_label
from merge_env import resources
from merge_env.config import load_scenario, scenario_names

ROOT = Path(__file__).resolve().parent.parent

# The wheel is built once, by one test worker: two builds of the same tree at once share its
# build/ directory and one of them fails (pyproject: --dist loadgroup).
pytestmark = pytest.mark.xdist_group("wheel")


def test_lookup_prefers_the_override_then_the_packaged_copy(tmp_path, monkeypatch) -> None:
    monkeypatch.delenv("MERGE_ENV_CONFIGS", raising=False)
    assert resources.config_dir() == ROOT / "configs"  # a source checkout: no _data
    fake_pkg = tmp_path / "merge_env"
    (fake_pkg / "_data" / "configs" / "scenarios").mkdir(parents=True)
    monkeypatch.setattr(resources, "_PACKAGE_DIR", fake_pkg)
    assert resources.config_dir() == fake_pkg / "_data" / "configs"
    monkeypatch.setenv("MERGE_ENV_CONFIGS", str(tmp_path / "mine"))
    assert resources.config_dir() == tmp_path / "mine"


def test_override_variable_selects_another_configs_tree(tmp_path, monkeypatch) -> None:
    (tmp_path / "scenarios").mkdir()
    (tmp_path / "scenarios" / "only-one.yaml").write_text("name: only-one\n", encoding="utf-8")
    monkeypatch.setenv("MERGE_ENV_CONFIGS", str(tmp_path))
    assert scenario_names() == ["only-one"]
    assert load_scenario("only-one").name == "only-one"


def test_shipped_models_have_names() -> None:
    assert resources.shipped_model_names() == ["ppo", "ppo-v0", "ppo-v1c", "sac", "sac-v0"]
    check_policy_spec("ppo")
    assert policy_label("sac") == "sac"
    assert resources.shipped_model("nope") is None


def test_lookups_work_from_another_directory(tmp_path) -> None:
    code = ("from merge_env.config import scenario_names;"
            "from merge_agents.mpc import load_mpc_config;"
            "from merge_env.resources import shipped_model_names;"
            "load_mpc_config(); print(scenario_names(), shipped_model_names())")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("MERGE_ENV_CONFIGS", None)
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, check=True,
                         capture_output=True, text=True).stdout
    assert "paper-1" in out and "'ppo'" in out


def _can_build_here() -> bool:
    """setuptools >= 70.1 builds wheels itself: no isolated build environment needed."""
    try:
        import setuptools
    except ImportError:
        return False
    return tuple(int(p) for p in setuptools.__version__.split(".")[:2]) >= (70, 1)


@pytest.fixture(scope="module")
def wheel_names(tmp_path_factory) -> set[str]:
    """The file names of a wheel built from this tree (built once for the module)."""
    out = tmp_path_factory.mktemp("wheel")
    isolation = [] if not _can_build_here() else ["--no-build-isolation"]
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", *isolation, "-q", "-w",
                    str(out), str(ROOT)], check=True, capture_output=True)
    (wheel,) = out.glob("merge_env-*.whl")
    return set(zipfile.ZipFile(wheel).namelist())


def test_wheel_import_names_are_unique_and_carry_every_module(wheel_names) -> None:
    """No top-level ``agents`` (other distributions install one): agents/ ships as
    merge_agents, and every source module of the three packages is in the wheel."""
    top = {n.split("/")[0] for n in wheel_names if not n.split("/")[0].endswith(".dist-info")}
    assert top == {"merge_env", "merge_agents", "merge_eval"}, top
    for src, installed in (("merge_env", "merge_env"), ("agents", "merge_agents"),
                           ("merge_eval", "merge_eval")):
        for path in (ROOT / src).rglob("*.py"):
            name = f"{installed}/{path.relative_to(ROOT / src).as_posix()}"
            assert name in wheel_names, name


def test_agents_directory_is_not_importable_as_agents() -> None:
    out = subprocess.run([sys.executable, "-c", "import agents"], cwd=ROOT,
                         capture_output=True, text=True)
    assert out.returncode != 0 and "merge_agents" in out.stderr


def test_wheel_carries_every_config_and_shipped_model(wheel_names) -> None:
    names = wheel_names
    wanted = [f"merge_env/_data/configs/{p.relative_to(ROOT / 'configs').as_posix()}"
              for p in (ROOT / "configs").rglob("*.yaml")]
    for suffix in resources.MODEL_SUFFIXES:
        wanted += [f"merge_env/_data/models/{p.name}" for p in (ROOT / "models").glob(f"*{suffix}")]
    assert len(wanted) >= 14
    missing = [w for w in wanted if w not in names]
    assert not missing, missing
    assert not [n for n in names if n.endswith((".csv", ".eval-random.json"))]
