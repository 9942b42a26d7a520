"""Synthetic voxel worlds for the hierarchy tests: rooms in a row joined by doorways."""

from __future__ import annotations

import itertools

import numpy as np

VOXEL = 0.1


def rooms_in_a_row(
    widths=(4.0, 4.0),
    *,
    depth: float = 4.0,
    height: float = 2.5,
    door: float = 0.9,
    door_h: float = 2.0,
    opening: float | None = None,
) -> tuple[np.ndarray, np.ndarray, list[tuple[float, float]]]:
    """(free_ijk, wall_ijk, room x-ranges) of rooms along x separated by 0.1 m walls with centred doorways.

    ``opening`` replaces every doorway by an opening of that width (m) over the full height.
    """
    nz = round(height / VOXEL)
    ny = round(depth / VOXEL)
    xs = [0]
    for w in widths:
        xs.append(xs[-1] + round(w / VOXEL) + 1)
    nx = xs[-1]
    wall = np.zeros((nx + 1, ny + 2, nz), dtype=bool)
    wall[0] = True
    wall[-1] = True
    wall[:, 0] = True
    wall[:, -1] = True
    yc = (ny + 2) // 2
    for x in xs[1:-1]:
        wall[x] = True
        w = opening if opening is not None else door
        h = nz if opening is not None else round(door_h / VOXEL)
        half = round(w / VOXEL / 2)
        wall[x, yc - half : yc + half, :h] = False
    free = ~wall
    ranges = [((xs[i] + 1) * VOXEL, xs[i + 1] * VOXEL) for i in range(len(widths))]
    return np.argwhere(free), np.argwhere(wall), ranges


# ----------------------------------------------------------------------------------- rendered sequences
def render_evidence(renderer, K: np.ndarray, T: np.ndarray, size: tuple[int, int], stamp: float):
    """LocalEvidence (exact depth, one-hot labels) of one rendered pinhole view."""
    from gem_occ_ros.predictor.base import labels_to_evidence
    from gem_occ_ros.types import LocalEvidence

    w, h = size
    r = renderer.render(K, T, w, h, shade=False)
    prob, conf = labels_to_evidence(
        r.semantic, (h, w), label_confidence=0.9, labelled_confidence=1.0, unlabelled_confidence=0.3
    )
    valid = r.depth > 0
    return LocalEvidence(
        depth=r.depth, sem_prob=prob, confidence=conf, valid=valid, K=K, T_world_cam=T, stamp=float(stamp)
    )


def look_around(xy, z: float, n: int, *, pitch_deg: float = 15.0, start: float = 0.0) -> list[np.ndarray]:
    """``n`` poses at one spot turning a full circle."""
    from gem_occ_ros.data.trajectory import look_rotation

    out = []
    for k in range(n):
        T = np.eye(4)
        T[:3, :3] = look_rotation(start + 2 * np.pi * k / n, np.deg2rad(pitch_deg))
        T[:3, 3] = (xy[0], xy[1], z)
        out.append(T)
    return out


def walk(points, z: float, *, step: float = 0.5, pitch_deg: float = 10.0) -> list[np.ndarray]:
    """Poses along a polyline looking where they go."""
    from gem_occ_ros.data.trajectory import look_rotation

    out = []
    for a, b in itertools.pairwise(points):
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        yaw = float(np.arctan2(b[1] - a[1], b[0] - a[0]))
        for k in range(n):
            p = a + (b - a) * k / n
            T = np.eye(4)
            T[:3, :3] = look_rotation(yaw, np.deg2rad(pitch_deg))
            T[:3, 3] = (p[0], p[1], z)
            out.append(T)
    return out


def room_hall_loop(scene) -> tuple[list[np.ndarray], int]:
    """Poses of one loop room -> hallway -> room in ``make_room_scene`` (the index where the return starts)."""
    room, hall = scene.rooms[0], scene.rooms[1]
    door = np.asarray(scene.doorways[0].center[:2])
    rc = 0.5 * (np.asarray(room.lo[:2]) + np.asarray(room.hi[:2]))
    hc = 0.5 * (np.asarray(hall.lo[:2]) + np.asarray(hall.hi[:2]))
    z = 1.5
    inside = door - np.array([0.0, 1.0])
    outside = np.array([door[0], hc[1]])
    poses = look_around(rc, z, 5)
    poses += walk([rc, inside, outside, hc], z, step=0.7)
    poses += look_around(hc, z, 5, start=np.pi / 2)
    # Down the hallway away from the door (the room out of sight), then back.
    far = np.array([hall.hi[0] - 0.6, hc[1]])
    poses += walk([hc, far], z, step=0.5)
    back = len(poses)
    poses += walk([far, outside, inside, rc], z, step=0.7)
    poses += look_around(rc, z, 5, start=0.3)
    return poses, back


def wall_view(*, x: float = 0.0, depth: float = 3.0, size: tuple[int, int] = (64, 48)):
    """LocalEvidence of a camera at (x, 0, 0) looking along +z at a flat wall ``depth`` away, no labels."""
    from gem_occ_ros.labels import NUM_CLASSES
    from gem_occ_ros.types import LocalEvidence

    w, h = size
    T = np.eye(4)
    T[0, 3] = x
    return LocalEvidence(
        depth=np.full((h, w), depth, np.float32), sem_prob=np.full((h, w, NUM_CLASSES), 1 / NUM_CLASSES, np.float32),
        confidence=np.ones((h, w), np.float32), valid=np.ones((h, w), bool),
        K=np.array([[50.0, 0, w / 2], [0, 50.0, h / 2], [0, 0, 1]]), T_world_cam=T,
    )  # fmt: skip


def inactive_floaters(state, sid: int, mu: np.ndarray, *, logodds: float = 2.0):
    """Put an inactive submap ``sid`` of isotropic 2 cm Gaussians centred at ``mu`` into a HierarchyState."""
    from gem_occ_ros.core.store import GaussianStore
    from gem_occ_ros.hierarchy.compact import CompactGaussians
    from gem_occ_ros.hierarchy.submap import Submap
    from gem_occ_ros.labels import NUM_CLASSES

    mu = np.asarray(mu, dtype=np.float64)
    n = len(mu)
    store = GaussianStore.from_arrays(
        {
            "mu": mu,
            "cov": np.tile([4e-4, 0, 0, 4e-4, 0, 4e-4], (n, 1)),
            "logodds": np.full(n, logodds),
            "prob": np.full((n, NUM_CLASSES), 1 / NUM_CLASSES),
        },
        cell_size=0.1,
    )
    sm = Submap(sid, mu.min(axis=0) - 0.1, mu.max(axis=0) + 0.1)
    sm.gaussians = CompactGaussians.from_store(store, anchor=np.zeros(3), float16=True)
    state.submaps[sid] = sm
    return sm
