"""Targets: visibility, sparse round trip, multi-resolution; metrics; sequence reading."""

from __future__ import annotations

import numpy as np
import pytest

from gem_occ_ros.data.grid import GridSpec, downsample_labels
from gem_occ_ros.data.metrics import observed_mask, occupancy_metrics, sequence_observed_mask
from gem_occ_ros.data.render import Renderer
from gem_occ_ros.data.sequence import HIOccSequence, SequenceWriter
from gem_occ_ros.data.targets import Target, default_tau
from gem_occ_ros.errors import DataError, InputError
from gem_occ_ros.labels import IGNORE


def test_targets_hold_no_voxel_behind_the_first_hit(room_seq):
    seq = HIOccSequence.open(room_seq)
    scene = seq.scene()
    r = Renderer(scene, shadows=False)
    checked = 0
    for vp in seq.viewpoints():
        if vp.target is None:
            continue
        t = vp.target
        assert t.grid.shape == (240, 240, 144) and t.grid.voxel_size == 0.02
        assert len(t.occupied) > 1000
        o = vp.observation
        c = o.T_world_cam[:3, 3]
        centres = t.grid.origin_array + (t.occupied[:, :3].astype(np.float64) + 0.5) * t.grid.voxel_size
        ray = centres - c
        hit_t, _, _ = r.cast(np.broadcast_to(c, ray.shape), ray)
        dist = np.linalg.norm(ray, axis=1)
        behind = dist * (1.0 - np.minimum(hit_t, 1.0))  # how far the voxel centre lies past the first hit
        tol = default_tau(t.grid.voxel_size) + t.grid.voxel_size
        assert np.mean(behind <= tol) >= 0.999, np.mean(behind <= tol)
        # And never more than a voxel or two past the camera's own depth at that pixel.
        Tcw = np.linalg.inv(o.T_world_cam)
        pc = centres @ Tcw[:3, :3].T + Tcw[:3, 3]
        u = np.round(o.K[0, 0] * pc[:, 0] / pc[:, 2] + o.K[0, 2]).astype(int)
        v = np.round(o.K[1, 1] * pc[:, 1] / pc[:, 2] + o.K[1, 2]).astype(int)
        assert np.all(pc[:, 2] > 0) and np.all((u >= 0) & (u < 160) & (v >= 0) & (v < 120))
        assert np.all(pc[:, 2] <= o.depth[v, u] + default_tau(0.02) + 1e-3)
        lab = t.labels()
        assert set(np.unique(lab)) <= set(range(12)) | {IGNORE}
        assert (lab == 0).sum() > ((lab > 0) & (lab != IGNORE)).sum()  # observed free space is there
        checked += 1
    assert checked == 3


def test_sparse_target_round_trip_and_multires(room_seq, tmp_path):
    t = HIOccSequence.open(room_seq)[0].target
    t.save(tmp_path / "t.npz")
    u = Target.load(tmp_path / "t.npz")
    assert u.grid == t.grid
    assert np.array_equal(u.occupied, t.occupied) and u.occupied.dtype == np.uint16
    assert np.array_equal(u.visible, t.visible) and np.array_equal(u.valid, t.valid)
    assert np.array_equal(u.labels(), t.labels())
    l4, _g4 = t.labels_at(0.04)
    l8, g8 = t.labels_at(0.08)
    assert l4.shape == (120, 120, 72) and l8.shape == (60, 60, 36)
    assert np.isclose(g8.voxel_size, 0.08) and g8.origin == t.grid.origin
    assert set(np.unique(l8)) - {IGNORE} and (l8 > 0).sum() > 0
    with pytest.raises(DataError):
        t.labels_at(0.03)
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(DataError):
        Target.load(tmp_path / "bad.npz")


def test_majority_vote_downsampling():
    lab = np.zeros((4, 4, 4), np.uint8)
    lab[:2, :2, :2] = 255
    lab[0, 0, 0] = 5
    lab[2:, 2:, 2:] = 3
    lab[3, 3, 3] = 0
    out = downsample_labels(lab, 2)
    assert out[0, 0, 0] == 5  # the only known child
    assert out[1, 1, 1] == 3
    assert out[1, 0, 0] == 0
    lab[:2, :2, :2] = 255
    assert downsample_labels(lab, 2)[0, 0, 0] == 255
    tie = np.zeros((2, 2, 2), np.uint8)
    tie[0] = 8
    assert downsample_labels(tie, 2)[0, 0, 0] == 8  # occupied wins a tie against free


def test_metrics_definitions():
    gt = np.array([0, 0, 3, 3, 5, 255], np.uint8)
    st = np.array([1, 2, 2, 2, 0, 2], np.uint8)
    lab = np.array([0, 3, 3, 5, 0, 5], np.uint8)
    m = occupancy_metrics(st, lab, gt)
    assert m.voxels == 5
    assert np.isclose(m.iou, 2 / 4)  # tp 2 (ids 2, 3), fp 1 (id 1), fn 1 (id 4)
    assert np.isclose(m.per_class["wall"], 1 / 3) and m.per_class["chair"] == 0.0  # wall: {2} of {1, 2, 3}
    assert np.isnan(m.per_class["bed"])
    assert np.isclose(m.miou, (1 / 3 + 0.0) / 2)
    k = np.array([1, 1, 1, 1, 0, 1], bool)
    assert np.isclose(occupancy_metrics(st, lab, gt, known=k).iou, 2 / 3)
    perfect = occupancy_metrics(None, gt, gt)
    assert perfect.iou == 1.0 and perfect.miou == 1.0
    with pytest.raises(InputError):
        occupancy_metrics(st[:3], lab, gt)


def test_observed_mask_and_scene_gt(room_seq):
    seq = HIOccSequence.open(room_seq)
    gt = seq.scene_gt()
    assert gt.grid.voxel_size == 0.05 and gt.labels.dtype == np.uint8 and gt.room_ids.max() == 2
    assert seq.scene_gt(0.1).grid.voxel_size == 0.1
    known = sequence_observed_mask(seq, gt.grid, stride=3)
    occ = gt.occupied()
    seen = (known & occ).sum() / occ.sum()
    assert 0.05 < seen < 0.9
    # The GT itself scores perfectly on what was seen.
    m = occupancy_metrics(None, gt.labels, gt.labels, known=known)
    assert m.iou == 1.0
    o = seq[0].observation
    single = observed_mask(gt.grid, [(o.K, o.T_world_cam, o.depth)])
    assert single.sum() < known.sum()


def test_sequence_reader_and_writer_errors(room_seq, tmp_path):
    seq = HIOccSequence.open(room_seq)
    assert len(seq) == 12 and seq.kind == "perspective" and seq.camera_names == ["camera"]
    vp = seq[3]
    o = vp.observation
    assert o.rgb.shape == (120, 160, 3) and o.depth.dtype == np.float32 and o.semantic.dtype == np.uint8
    assert 0.3 < np.median(o.depth[o.depth > 0]) < 8.0
    assert vp.target is None and seq[4].target is not None
    assert np.allclose(seq.poses()[3], o.T_world_cam)
    with pytest.raises(DataError):
        HIOccSequence.open(tmp_path)
    (tmp_path / "meta.json").write_text('{"format": "other"}')
    with pytest.raises(DataError):
        HIOccSequence.open(tmp_path)
    with pytest.raises(InputError):
        SequenceWriter(room_seq, kind="perspective", scene_id="x")
    with pytest.raises(InputError):
        SequenceWriter(tmp_path / "new", kind="fisheye", scene_id="x")


def test_grid_helpers():
    g = GridSpec.covering((0, 0, 0), (1.0, 0.5, 0.26), 0.1)
    assert g.shape == (10, 5, 3)
    idx, inside = g.index_of(np.array([[0.05, 0.05, 0.05], [1.5, 0, 0]]))
    assert inside.tolist() == [True, False] and idx[0].tolist() == [0, 0, 0]
    assert GridSpec.from_dict(g.to_dict()) == g
