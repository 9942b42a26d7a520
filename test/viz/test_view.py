"""gem-occ view: a PNG of a saved map (top-down semantics and a slice) that shows the map's classes where they are."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bag"))
from bag_synth import make_frames

from gem_occ_ros import Mapper, MapperConfig
from gem_occ_ros.cli import main as cli
from gem_occ_ros.labels import CLASS_COLORS, CLASS_NAMES
from gem_occ_ros.viz.map_picture import map_grid

# The synthetic frames see one plane 2 m ahead; their label image is cut in three bands of rows, so the map
# holds three classes side by side along y: wall (low y), table, furniture (high y).
BANDS = (3, 8, 10)
ABSENT = 6  # bed: not in the map, so never drawn in the map panel


def _banded_map() -> Mapper:
    m = Mapper(MapperConfig())
    for o in make_frames(4, h=48, w=64):
        sem = np.empty_like(o.semantic)
        for k, label in enumerate(BANDS):
            sem[k * 16 : (k + 1) * 16] = label
        o.semantic = sem
        m.integrate(o)
    return m


def _colour_mask(rgb: np.ndarray, label: int) -> np.ndarray:
    return (rgb == CLASS_COLORS[label]).all(axis=-1)


def test_view_draws_the_map_classes_where_the_map_has_them(tmp_path, capsys):
    m = _banded_map()
    m.save(tmp_path / "map.gemocc")
    assert cli(["view", str(tmp_path / "map.gemocc"), "--out", str(tmp_path / "map.png")]) == 0
    assert "wrote" in capsys.readouterr().out
    img = Image.open(tmp_path / "map.png")
    assert img.size[0] > 600 and img.size[1] > 300
    g = map_grid(m, voxel=0.1)
    assert set(BANDS) <= {int(v) for v in np.unique(g.labels)}  # the map itself holds the three classes

    rgb = np.asarray(img.convert("RGB"))
    panel = rgb[:, : int(0.45 * rgb.shape[1])]  # the top-down panel; the legend lies to the right
    counts = np.unique(panel.reshape(-1, 3), axis=0, return_counts=True)[1]
    assert (counts > 50).sum() >= 5, "the map panel is (nearly) uniform"
    assert counts.max() < 0.9 * panel.shape[0] * panel.shape[1]
    rows = {}
    for label in BANDS:
        mask = _colour_mask(panel, label)
        assert mask.sum() > 2000, f"{CLASS_NAMES[label - 1]} ({label}) is barely drawn: {mask.sum()} pixels"
        rows[label] = np.nonzero(mask)[0].mean()
    # y grows upwards in the picture: the wall band (low y) is drawn lowest, furniture (high y) highest.
    assert rows[3] > rows[8] > rows[10], rows
    assert not _colour_mask(panel, ABSENT).any()
    # The legend names what the map holds: each class colour is there, to the right of the panels.
    legend = rgb[:, int(0.9 * rgb.shape[1]) :]
    for label in BANDS:
        assert _colour_mask(legend, label).sum() > 20, CLASS_NAMES[label - 1]


def test_a_map_built_without_labels_is_drawn_occupied_not_unknown(tmp_path):
    """Frames without a semantic image map geometry with no class: drawn in the no-label grey, with its legend."""
    from gem_occ_ros.viz.map_picture import _NO_LABEL_RGB, NO_LABEL, render_map_picture

    m = Mapper(MapperConfig())
    for o in make_frames(4, h=48, w=64):
        o.semantic = None
        m.integrate(o)
    g = map_grid(m, voxel=0.1)
    assert (g.labels == NO_LABEL).sum() > 100
    assert not ((g.labels >= 1) & (g.labels <= 11)).any()
    rgb = np.asarray(Image.open(render_map_picture(m, tmp_path / "map.png", grid=g)).convert("RGB"))
    panel = rgb[:, : int(0.45 * rgb.shape[1])]
    assert (panel == np.array(_NO_LABEL_RGB, np.uint8)).all(axis=-1).sum() > 2000


def test_view_bad_map_is_one_line_error(tmp_path, capsys):
    (tmp_path / "bad.gemocc").write_bytes(b"nonsense")
    assert cli(["view", str(tmp_path / "bad.gemocc"), "--out", str(tmp_path / "x.png")]) == 2
    assert capsys.readouterr().err.count("\n") == 1
