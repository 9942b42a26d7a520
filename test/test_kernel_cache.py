"""The numba cache folder follows the core's source: a changed core function cannot leave a stale kernel."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from gem_occ_ros import kernel_cache

PACKAGE = Path(kernel_cache.__file__).resolve().parent


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    """A copy of the parts of the package the hash reads, plus a module outside them."""
    pkg = tmp_path / "gem_occ_ros"
    shutil.copytree(PACKAGE / "core", pkg / "core", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(PACKAGE / "labels.py", pkg / "labels.py")
    (pkg / "hierarchy").mkdir()
    (pkg / "hierarchy" / "rasterize.py").write_text("x = 1\n")
    return pkg


def test_a_change_to_the_core_or_the_labels_moves_the_cache_folder(tree: Path, tmp_path: Path) -> None:
    base = tmp_path / "cache"
    first = kernel_cache.kernel_cache_dir(tree, base=base)
    assert kernel_cache.kernel_cache_dir(tree, base=base) == first  # the same source, the same folder
    assert kernel_cache.kernel_cache_dir(PACKAGE, base=base) == first  # the copy hashes like the package
    (tree / "hierarchy" / "rasterize.py").write_text("x = 2\n")  # numba's own check covers this file
    assert kernel_cache.kernel_cache_dir(tree, base=base) == first
    query = tree / "core" / "query.py"
    query.write_text(query.read_text() + "\n# a changed rule\n")
    second = kernel_cache.kernel_cache_dir(tree, base=base)
    assert second != first and second.parent == base
    labels = tree / "labels.py"
    labels.write_text(labels.read_text() + "\n")
    assert kernel_cache.kernel_cache_dir(tree, base=base) not in (first, second)


def test_prepare_makes_the_folder_prunes_old_versions_and_leaves_a_users_setting(
    tree: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    base = tmp_path / "cache"
    old = [base / f"old{i}" for i in range(kernel_cache.KEEP + 2)]
    for i, d in enumerate(old):
        d.mkdir(parents=True)
        os.utime(d, (1000.0 + i, 1000.0 + i))
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    got = Path(kernel_cache.prepare(tree, base=base))
    assert got == kernel_cache.kernel_cache_dir(tree, base=base) and got.is_dir()
    kept = sorted(p.name for p in base.iterdir() if p != got)
    assert kept == sorted(d.name for d in old[-kernel_cache.KEEP :])  # the most recently used ones
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "mine"))
    assert kernel_cache.prepare(tree, base=base) == ""


def test_importing_the_package_points_numba_at_the_folder(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    code = "import gem_occ_ros, numba; print(numba.config.CACHE_DIR)"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    expected = kernel_cache.kernel_cache_dir(PACKAGE, base=tmp_path / "gem_occ_ros" / "numba")
    assert out.stdout.strip() == str(expected)
