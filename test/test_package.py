"""package.xml declares every package the code imports: a new import without a declaration fails here."""

from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("gem_occ_ros", "msg_adapters", "launch")
PROJECT = {"gem_occ_ros", "msg_adapters"}
# Python libraries and their rosdep keys (rosdistro's rosdep/python.yaml).
PYTHON_KEYS = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "numba": "python3-numba",
    "torch": "python3-torch",
    "yaml": "python3-yaml",
    "PIL": "python3-pil",
    "matplotlib": "python3-matplotlib",
    "tqdm": "python3-tqdm",
}
# Installed from pip (requirements.txt) only; package.xml says so in a comment.
PIP_ONLY = {"rosbags": "rosbags", "mcap": "mcap", "pyoctomap": "pyoctomap", "embreex": "embreex"}


def imported_modules() -> dict[str, set[str]]:
    """Top-level module name -> the files importing it, over the package sources and the launch files."""
    found: dict[str, set[str]] = {}
    for folder in SOURCES:
        for path in sorted((ROOT / folder).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
                names: list[str] = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                for name in names:
                    found.setdefault(name.split(".")[0], set()).add(str(path.relative_to(ROOT)))
    return found


def declared() -> set[str]:
    root = ET.parse(ROOT / "package.xml").getroot()
    return {e.text.strip() for e in root if e.tag in ("depend", "exec_depend") and e.text}


def test_every_imported_package_is_declared():
    deps, missing = declared(), []
    for module, files in sorted(imported_modules().items()):
        if module in sys.stdlib_module_names or module in PROJECT or module in PIP_ONLY:
            continue
        key = PYTHON_KEYS.get(module, module)  # a ROS package's rosdep key is its own name
        if key not in deps:
            missing.append(f"{module} (key {key}; imported by {', '.join(sorted(files)[:3])})")
    assert not missing, "package.xml lacks an exec_depend for: " + "; ".join(missing)


def test_the_ros_packages_of_the_node_are_among_the_imports():
    # The scan itself works: it sees the node's message packages, rclpy and the launch file's imports.
    found = imported_modules()
    for module in ("rclpy", "rcl_interfaces", "builtin_interfaces", "sensor_msgs", "gem_occ_interfaces"):
        assert module in found, module
    assert {"launch", "launch_ros", "ament_index_python"} <= set(found)


def test_pip_only_libraries_are_pinned_and_named_in_package_xml():
    requirements = (ROOT / "requirements.txt").read_text()
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    root = ET.parse(ROOT / "package.xml", parser).getroot()
    comments = " ".join(c.text or "" for c in root.iter(ET.Comment))
    for module, pip_name in PIP_ONLY.items():
        assert f"\n{pip_name}==" in requirements, pip_name
        assert module in comments, f"package.xml should say where {module} comes from"
