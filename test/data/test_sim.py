"""Simulator: geometry, determinism, trajectories, panoramas, noise, the command."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import csgraph, csr_matrix

from gem_occ_ros.cli import main as cli_main
from gem_occ_ros.data.layout import make_building, make_room_scene
from gem_occ_ros.data.noise import NoiseConfig, apply_depth_noise, apply_pose_noise
from gem_occ_ros.data.sequence import HIOccSequence
from gem_occ_ros.data.sim import iter_frames, make_scene, random_views
from gem_occ_ros.data.trajectory import trajectory
from gem_occ_ros.errors import InputError
from gem_occ_ros.labels import NUM_CLASSES
from gem_occ_ros.types import ObservationGroup


def _backproject(K, T, depth, stride=1):
    v, u = np.nonzero(depth[::stride, ::stride] > 0)
    u, v = u * stride, v * stride
    z = depth[v, u].astype(np.float64)
    pc = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=1)
    return pc @ T[:3, :3].T + T[:3, 3]


def test_rendered_depth_lands_in_occupied_gt_voxels(room_seq):
    seq = HIOccSequence.open(room_seq)
    gt = seq.scene().voxelize(0.02)
    occ = gt.occupied()
    tol = 0.02
    offsets = np.array([[0, 0, 0]] + [s * e for e in np.eye(3) for s in (tol, -tol)])
    fractions = []
    for i in (0, 5, 11):
        o = seq[i].observation
        p = _backproject(o.K, o.T_world_cam, o.depth)
        hit = np.zeros(len(p), dtype=bool)
        for off in offsets:
            idx, inside = gt.grid.index_of(p + off)
            ii = idx[inside]
            hit[inside] |= occ[ii[:, 0], ii[:, 1], ii[:, 2]]
        fractions.append(hit.mean())
    assert min(fractions) >= 0.99, fractions


def test_every_room_scene_has_all_classes():
    for seed in range(4):
        labels = {b.label for b in make_room_scene(seed).boxes}
        assert labels == set(range(1, NUM_CLASSES + 1))


def test_determinism_per_seed():
    def run(seed):
        sc = make_scene("room", seed)
        return [f.observation for f in iter_frames(sc, seed, frames=3, width=64, height=48, noise="mild")]

    a, b, c = run(7), run(7), run(8)
    for x, y in zip(a, b):
        assert np.array_equal(x.rgb, y.rgb)
        assert np.array_equal(x.depth, y.depth)
        assert np.array_equal(x.semantic, y.semantic)
        assert np.array_equal(x.T_world_cam, y.T_world_cam)
    assert not np.array_equal(a[0].rgb, c[0].rgb)


def test_building_rooms_doors_and_two_storey_tour():
    sc = make_building(5, floors=2)
    rooms = [r for r in sc.rooms if r.kind == "room"]
    assert len(rooms) >= 8  # at least 4 per storey
    ids = [r.id for r in sc.rooms]
    n = max(ids) + 1
    pairs = sc.adjacency()
    m = csr_matrix((np.ones(len(pairs)), ([a for a, _ in pairs], [b for _, b in pairs])), shape=(n, n))
    _ncomp, lab = csgraph.connected_components(m, directed=False)
    assert len(set(lab[ids])) == 1, "room graph must be connected"
    gt = sc.voxelize(0.1)
    assert set(np.unique(gt.room_ids)) - {0} == set(ids)
    poses = trajectory(sc, 200, 5)
    z = np.array([T[2, 3] for T in poses])
    storey = rooms[-1].lo[2]
    assert z.min() < 2.0 and z.max() > storey + 1.0, "tour must climb to the upper storey"
    # Collision-free: every camera centre is inside a room interior, not inside any box.
    c = np.array([T[:3, 3] for T in poses])
    assert np.all(sc.room_at(c, margin=0.13) > 0)  # in a room, or passing a door in a wall
    assert np.all(sc.labels_at(c) == 0)
    # The tour leaves the first room it visits and comes back to it.
    rid = sc.room_at(c)
    first = rid[0]
    left = np.flatnonzero(rid != first)
    assert len(left) and np.any(rid[left[0] :] == first)


def test_larger_buildings_have_the_rooms_asked_for_and_keep_the_default_one():
    default = make_building(4, floors=2)
    # The seed's own building is what it was before the option existed (its sequences stay reproducible).
    assert (len(default.rooms), len(default.boxes)) == (11, 443)
    assert np.allclose(default.rooms[-1].hi, [8.4894, -0.12, 5.5796], atol=1e-4)
    big = make_scene("building", 4, floors=2, rooms_per_side=6)
    rooms = [r for r in big.rooms if r.kind == "room"]
    assert len(rooms) == 2 * 2 * 6  # two storeys, both sides of the corridor
    # Every room has its door to the corridor: the room graph stays connected.
    ids = [r.id for r in big.rooms]
    pairs = big.adjacency()
    m = csr_matrix((np.ones(len(pairs)), ([a for a, _ in pairs], [b for _, b in pairs])), shape=(max(ids) + 1,) * 2)
    _ncomp, lab = csgraph.connected_components(m, directed=False)
    assert len(set(lab[ids])) == 1
    lo, hi = big.bounds(margin=0.0)
    d_lo, d_hi = default.bounds(margin=0.0)
    assert hi[0] - lo[0] > 1.8 * (d_hi[0] - d_lo[0])
    with pytest.raises(InputError, match=r"rooms_per_side must be in 2\.\.12, got 13"):
        make_scene("building", 4, rooms_per_side=13)


def test_pano_group_has_six_consistent_subcameras(pano_seq):
    seq = HIOccSequence.open(pano_seq)
    assert seq.kind == "panoramic"
    vp = seq[1]
    g = vp.observation
    assert isinstance(g, ObservationGroup) and len(g) == 6
    centres = np.array([o.T_world_cam[:3, 3] for o in g])
    assert np.allclose(centres, centres[0])
    fwd = np.array([o.T_world_cam[:3, 2] for o in g])
    for o in g:
        R = o.T_world_cam[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.isclose(np.linalg.det(R), 1.0)
        assert o.rgb.shape == (48, 48, 3) and np.isclose(o.K[0, 0], 24.0)
    # front, right, back, left are horizontal and 90 degrees apart; up / down look along +-z.
    assert np.allclose(fwd[:4, 2], 0, atol=1e-9)
    for a in range(4):
        assert np.isclose(fwd[a] @ fwd[(a + 1) % 4], 0, atol=1e-9)
        assert np.isclose(np.cross(fwd[(a + 1) % 4], fwd[a])[2], 1.0)  # right is clockwise seen from above
    assert np.allclose(fwd[4], [0, 0, 1]) and np.allclose(fwd[5], [0, 0, -1])
    assert {o.camera for o in g} == {f"cam_{f}" for f in ("front", "right", "back", "left", "up", "down")}
    assert vp.target is not None and vp.target.grid.shape == (120, 120, 60)
    assert (pano_seq / "overview.png").stat().st_size > 10_000
    assert seq.doorways and seq.rooms


def test_noise_models():
    rng = np.random.default_rng(0)
    depth = np.full((60, 80), 3.0, np.float32)
    depth[:5] = 0
    sem = np.full((60, 80), 3, np.uint8)
    d = apply_depth_noise(depth, sem, NoiseConfig.level("mild"), rng)
    assert np.all(d[:5] == 0)
    ok = d > 0
    assert 0.005 < np.std(d[ok] - 3.0) < 0.03  # sigma(3 m) = 0.0012 + 0.0019 * 2.6^2 = 1.4 cm
    assert 0.002 < 1 - ok[5:].mean() < 0.05
    T = np.eye(4)
    Tn = apply_pose_noise(T, NoiseConfig.level("mild"), rng)
    assert np.linalg.norm(Tn[:3, 3]) < 0.1 and np.allclose(Tn[:3, :3] @ Tn[:3, :3].T, np.eye(3))
    assert not NoiseConfig.level("none").enabled


def test_random_views_for_training():
    views = random_views(make_scene("room", 2), 3, 0, width=48, height=36)
    assert len(views) == 3
    for o in views:
        o.validate()
        assert (o.depth > 0).mean() > 0.95 and o.semantic.max() <= NUM_CLASSES


def test_sim_command_prints_rate(tmp_path, capsys):
    rc = cli_main(
        [
            "sim",
            "--scene",
            "room",
            "--seed",
            "1",
            "--out",
            str(tmp_path / "s"),
            "--frames",
            "4",
            "--width",
            "64",
            "--height",
            "48",
            "--no-targets",
            "--no-picture",
            "--noise",
        ]
    )
    assert rc == 0
    assert "frames/s" in capsys.readouterr().out
    seq = HIOccSequence.open(tmp_path / "s")
    assert len(seq) == 4 and seq.meta["sim"]["noise"] == "mild"
    assert cli_main(["sim", "--scene", "room", "--out", str(tmp_path / "s"), "--frames", "2"]) == 2  # not empty


@pytest.mark.parametrize("bad", [["--frames", "0"], ["--width", "4"]])
def test_sim_rejects_bad_options(tmp_path, bad):
    assert cli_main(["sim", "--out", str(tmp_path / "x"), *bad]) == 2
