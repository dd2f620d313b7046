"""Stale numba caches are dropped when any source they compile from changes."""

from __future__ import annotations

from merge_env.numba_cache import STAMP, purge_stale_cache


def _package(tmp_path):
    pkg, dep = tmp_path / "pkg", tmp_path / "dep"
    for d in (pkg, dep):
        (d / "__pycache__").mkdir(parents=True)
        (d / "mod.py").write_text("x = 1\n")
    return pkg, dep


def test_cache_files_survive_while_sources_are_unchanged(tmp_path, monkeypatch):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    pkg, dep = _package(tmp_path)
    assert purge_stale_cache(pkg, [dep])  # first stamp
    cached = pkg / "__pycache__" / "mod.f-1.py311.nbi"
    cached.write_text("index")
    assert not purge_stale_cache(pkg, [dep])
    assert cached.exists()


def test_editing_a_dependency_purges_the_callers_cache(tmp_path, monkeypatch):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    pkg, dep = _package(tmp_path)
    purge_stale_cache(pkg, [dep])
    index = pkg / "__pycache__" / "mod.f-1.py311.nbi"
    data = pkg / "__pycache__" / "mod.f-1.py311.1.nbc"
    index.write_text("index")
    data.write_text("code")
    (dep / "mod.py").write_text("x = 2\n")
    assert purge_stale_cache(pkg, [dep])
    assert not index.exists() and not data.exists()
    assert (pkg / "__pycache__" / STAMP).exists()
    assert not purge_stale_cache(pkg, [dep])


def test_redirected_cache_is_left_to_numba(tmp_path, monkeypatch):
    pkg, dep = _package(tmp_path)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "elsewhere"))
    assert not purge_stale_cache(pkg, [dep])


def test_a_subpackage_is_part_of_its_packages_sources(tmp_path, monkeypatch):
    """merge_env.safety's kernels inline merge_env's and the other way round: editing either
    drops both caches."""
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    pkg, dep = _package(tmp_path)
    sub = pkg / "sub"
    (sub / "__pycache__").mkdir(parents=True)
    (sub / "kernels.py").write_text("y = 1\n")
    purge_stale_cache(pkg, [dep])
    outer = pkg / "__pycache__" / "mod.f-1.py311.nbi"
    inner = sub / "__pycache__" / "kernels.g-1.py311.nbi"
    for path in (outer, inner):
        path.write_text("index")
    assert not purge_stale_cache(pkg, [dep])
    (sub / "kernels.py").write_text("y = 2\n")
    assert purge_stale_cache(pkg, [dep])
    assert not outer.exists() and not inner.exists()
