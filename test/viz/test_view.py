"""gem-occ view: a PNG of a saved map (top-down semantics and a slice)."""

from __future__ import annotations

import sys
from pathlib import Path

from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bag"))
from bag_synth import make_frames

from gem_occ_ros.cli import main as cli
from gem_occ_ros.config import MapperConfig
from gem_occ_ros.mapper import Mapper
from gem_occ_ros.viz.map_picture import map_grid


def test_view_writes_png(tmp_path, capsys):
    m = Mapper(MapperConfig())
    for o in make_frames(4, h=48, w=64):
        m.integrate(o)
    m.save(tmp_path / "map.gemocc")
    assert cli(["view", str(tmp_path / "map.gemocc"), "--out", str(tmp_path / "map.png")]) == 0
    assert "wrote" in capsys.readouterr().out
    img = Image.open(tmp_path / "map.png")
    assert img.size[0] > 600 and img.size[1] > 300
    g = map_grid(m, voxel=0.1)
    assert (g.labels == 3).any()  # the wall of the synthetic frames is drawn in its class


def test_view_bad_map_is_one_line_error(tmp_path, capsys):
    (tmp_path / "bad.gemocc").write_bytes(b"nonsense")
    assert cli(["view", str(tmp_path / "bad.gemocc"), "--out", str(tmp_path / "x.png")]) == 2
    assert capsys.readouterr().err.count("\n") == 1
