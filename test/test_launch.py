"""launch/gem_occ.launch.py and config/gem_occ.rviz, without the launch and RViz packages (no wheels of them).

The launch file runs against small stand-ins of the launch API: it must name only files that setup.py installs,
only declared parameters, and remap only topics the node subscribes (the inputs table of docs/interfaces.md).
The RViz config must show topics the node publishes, with the QoS the node publishes them with.
"""

from __future__ import annotations

import importlib.util
import re
import runpy
import shutil
import sys
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import setuptools
import yaml

from gem_occ_ros.config import NODE_NAME, MapperConfig

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / "launch" / "gem_occ.launch.py"
RVIZ = ROOT / "config" / "gem_occ.rviz"
SHARE = "share/gem_occ_ros"


# ---------------------------------------------------------------- stand-ins of the launch API
class _Argument:
    def __init__(self, name: str, *, default_value: str = "", description: str = "") -> None:
        self.name, self.default_value, self.description = name, default_value, description


class _Configuration:
    def __init__(self, name: str) -> None:
        self.name = name

    def perform(self, context: _Context) -> str:
        return context.launch_configurations[self.name]


class _Context:
    def __init__(self, configurations: dict[str, str]) -> None:
        self.launch_configurations = configurations


class _Opaque:
    def __init__(self, *, function: Callable[[_Context], list[Any]]) -> None:
        self.function = function


class _Description:
    def __init__(self, entities: list[Any]) -> None:
        self.entities = entities


class _Node:
    def __init__(self, **kwargs: Any) -> None:
        self.kwargs = kwargs


def _module(name: str, **attrs: Any) -> types.ModuleType:
    m = types.ModuleType(name)
    m.__dict__.update(attrs)
    return m


# ---------------------------------------------------------------- fixtures
@pytest.fixture
def setup_kwargs(monkeypatch) -> dict[str, Any]:
    """The keyword arguments setup.py passes to setuptools.setup (run from the repo root)."""
    captured: dict[str, Any] = {}
    monkeypatch.setattr(setuptools, "setup", lambda **kw: captured.update(kw))
    monkeypatch.chdir(ROOT)
    runpy.run_path(str(ROOT / "setup.py"), run_name="__main__")
    return captured


@pytest.fixture
def install(setup_kwargs, tmp_path) -> Path:
    """An install prefix holding exactly the data files setup.py installs."""
    for dest, files in setup_kwargs["data_files"]:
        (tmp_path / dest).mkdir(parents=True, exist_ok=True)
        for f in files:
            shutil.copy(ROOT / f, tmp_path / dest / Path(f).name)
    return tmp_path


@pytest.fixture
def launch_file(monkeypatch, install) -> types.ModuleType:
    """launch/gem_occ.launch.py imported against the stand-ins, its package share in ``install``."""
    share = lambda package: str(install / "share" / package)  # noqa: E731
    fakes = {
        "launch": _module("launch", LaunchContext=_Context, LaunchDescription=_Description),
        "launch.actions": _module("launch.actions", DeclareLaunchArgument=_Argument, OpaqueFunction=_Opaque),
        "launch.substitutions": _module("launch.substitutions", LaunchConfiguration=_Configuration),
        "launch_ros": _module("launch_ros"),
        "launch_ros.actions": _module("launch_ros.actions", Node=_Node),
        "ament_index_python": _module("ament_index_python"),
        "ament_index_python.packages": _module("ament_index_python.packages", get_package_share_directory=share),
    }
    for name, module in fakes.items():
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location("gem_occ_launch", LAUNCH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _run(launch_file: types.ModuleType, **args: str) -> tuple[dict[str, _Argument], _Node]:
    """The declared arguments and the node the launch file starts with ``args`` over the defaults."""
    description = launch_file.generate_launch_description()
    declared = {e.name: e for e in description.entities if isinstance(e, _Argument)}
    unknown = set(args) - set(declared)
    assert not unknown, unknown
    context = _Context({name: a.default_value for name, a in declared.items()} | args)
    (opaque,) = [e for e in description.entities if isinstance(e, _Opaque)]
    (node,) = opaque.function(context)
    return declared, node


def _doc_topics(heading: str) -> set[str]:
    """Backticked topics in the first column of the table after ``heading`` in docs/interfaces.md's node section."""
    text = (ROOT / "docs" / "interfaces.md").read_text()
    section = text[text.index("## The ROS 2 node") :]
    table = section[section.index(heading) :].split("\n\n")[1]
    return {m for row in table.splitlines() for m in re.findall(r"^\| `([^`]+)`", row)}


def _subscribed(camera: str) -> set[str]:
    return {t.replace("<cam>", camera) for t in _doc_topics("Inputs, per camera")}


# ---------------------------------------------------------------- the launch file
def test_the_launch_file_compiles():
    compile(LAUNCH.read_text(), str(LAUNCH), "exec")


def test_setup_installs_the_launch_file_the_rviz_config_and_the_parameters(setup_kwargs):
    installed = {f"{dest}/{Path(f).name}" for dest, files in setup_kwargs["data_files"] for f in files}
    for path in ("launch/gem_occ.launch.py", "config/gem_occ.rviz", "config/gem_occ.yaml", "package.xml"):
        assert f"{SHARE}/{path}" in installed, path
    for f in (f for _, files in setup_kwargs["data_files"] for f in files):
        assert (ROOT / f).is_file(), f


def test_defaults_start_the_installed_node_with_the_installed_parameters(launch_file, install, setup_kwargs):
    declared, node = _run(launch_file)
    assert {"params_file", "namespace", "use_sim_time", "image_topic", "depth_topic", "camera_info_topic"} <= set(
        declared
    )
    assert all(a.description for a in declared.values())
    kw = node.kwargs
    scripts = {s.split("=")[0].strip() for s in setup_kwargs["entry_points"]["console_scripts"]}
    assert kw["package"] == setup_kwargs["name"] and kw["executable"] in scripts and kw["name"] == NODE_NAME
    params_file, overrides = kw["parameters"]
    assert Path(params_file) == install / SHARE / "config" / "gem_occ.yaml" and Path(params_file).is_file()
    assert MapperConfig.from_yaml(params_file) is not None
    assert overrides == {"use_sim_time": False} and kw["remappings"] == [] and kw["namespace"] == ""


def test_a_realsense_style_launch_remaps_subscribed_topics_and_sets_declared_parameters(launch_file):
    _, node = _run(
        launch_file,
        params_file="/robot.yaml",
        namespace="robot1",
        image_topic="/camera/color/image_raw/compressed",
        depth_topic="/camera/aligned_depth_to_color/image_raw",
        camera_info_topic="/camera/color/camera_info",
        pose_topic="/odom",
        semantic_topic="/segmenter/labels",
        use_sim_time="true",
    )
    kw = node.kwargs
    remaps = dict(kw["remappings"])
    assert remaps == {
        "camera/image/compressed": "/camera/color/image_raw/compressed",
        "camera/depth": "/camera/aligned_depth_to_color/image_raw",
        "camera/camera_info": "/camera/color/camera_info",
        "camera/pose": "/odom",
        "camera/semantic": "/segmenter/labels",
    }
    assert set(remaps) <= _subscribed("camera")
    params_file, overrides = kw["parameters"]
    assert params_file == "/robot.yaml" and kw["namespace"] == "robot1"
    assert overrides == {"use_sim_time": True, "node.image_transport": ["compressed"], "node.depth_transport": ["raw"]}
    # Every parameter set is declared, and its value passes the configuration's own checks.
    flat = {s.name: s.value for s in MapperConfig().iter_parameters()}
    set_params = {k: v for k, v in overrides.items() if k != "use_sim_time"}  # rclpy's own parameter
    assert set(set_params) <= set(flat)
    MapperConfig.from_flat(flat | set_params)


def test_transports_follow_the_topic_name_or_the_argument(launch_file):
    _, node = _run(
        launch_file, camera="front", depth_topic="/cam/depth/compressedDepth", image_topic="/cam/color/image_raw"
    )
    remaps = dict(node.kwargs["remappings"])
    assert remaps == {
        "front/depth/compressedDepth": "/cam/depth/compressedDepth",
        "front/image": "/cam/color/image_raw",
    }
    assert set(remaps) <= _subscribed("front")
    assert node.kwargs["parameters"][1]["node.depth_transport"] == ["compressedDepth"]
    _, node = _run(launch_file, image_topic="/cam/jpeg", image_transport="compressed")
    assert dict(node.kwargs["remappings"]) == {"camera/image/compressed": "/cam/jpeg"}
    with pytest.raises(ValueError, match="one of raw, compressed"):
        _run(launch_file, image_topic="/cam/x", image_transport="theora")


# ---------------------------------------------------------------- the RViz config
def _displays() -> list[dict[str, Any]]:
    doc = yaml.safe_load(RVIZ.read_text())
    return doc["Visualization Manager"]["Displays"]


def test_rviz_config_shows_the_published_maps_in_the_map_frame():
    doc = yaml.safe_load(RVIZ.read_text())
    assert doc["Visualization Manager"]["Global Options"]["Fixed Frame"] == MapperConfig().map_frame
    topics = {d["Class"].split("/")[-1]: d["Topic"]["Value"] for d in _displays() if "Topic" in d}
    assert topics == {
        "PointCloud2": "/gem_occ/occupied_voxels",
        "MarkerArray": "/gem_occ/submap_graph_markers",
        "Map": "/gem_occ/occupancy_grid",
    }
    published = _doc_topics("Outputs:")
    assert {t.lstrip("/") for t in topics.values()} <= published


def test_rviz_cloud_is_coloured_from_the_rgb_field_at_the_published_voxel_size():
    import numpy as np

    import msg_adapters as ma

    (cloud,) = [d for d in _displays() if d["Class"].endswith("/PointCloud2")]
    assert cloud["Color Transformer"] == "RGB8" and cloud["Style"] == "Boxes"
    assert cloud["Size (m)"] == MapperConfig().node.publish_resolution
    msg = ma.voxels_to_pointcloud2(
        np.zeros((1, 3), np.float32), np.ones(1, np.uint8), np.ones(1, np.float32), stamp=None, frame_id="map"
    )
    assert "rgb" in [f.name for f in msg.fields]


def test_rviz_qos_matches_the_node_publisher_profiles():
    # The live publishers are checked too, in test/ros/test_node_parameters.py.
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    from gem_occ_ros.ros.qos import grid_qos, map_output_qos

    profiles = {"/gem_occ/occupancy_grid": grid_qos()}
    durability = {DurabilityPolicy.TRANSIENT_LOCAL: "Transient Local", DurabilityPolicy.VOLATILE: "Volatile"}
    reliability = {ReliabilityPolicy.RELIABLE: "Reliable", ReliabilityPolicy.BEST_EFFORT: "Best Effort"}
    for d in _displays():
        if "Topic" in d:
            qos = profiles.get(d["Topic"]["Value"], map_output_qos())
            assert d["Topic"]["Durability Policy"] == durability[qos.durability], d["Name"]
            assert d["Topic"]["Reliability Policy"] == reliability[qos.reliability], d["Name"]
            assert d["Topic"]["Depth"] >= qos.depth, d["Name"]
