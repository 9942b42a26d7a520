"""The HIOcc simulator: procedural scenes rendered along a trajectory into a HIOcc sequence with exact GT.

In memory::

    scene = make_scene("building", seed=3, floors=2)
    for f in iter_frames(scene, seed=3, frames=100, width=320, height=240):
        f.observation          # Observation (or ObservationGroup with pano=True), noisy if asked
        f.target               # Target or None
    views = random_views(scene, 64, seed=0)   # Observations from random collision-free poses (training)

On disk: ``simulate("room", 0, out="out/sim/room_0")`` (what ``gem-occ sim`` runs).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gem_occ_ros.data.layout import make_building, make_room_scene
from gem_occ_ros.data.noise import NoiseConfig, apply_depth_noise, apply_label_noise, apply_pose_noise
from gem_occ_ros.data.render import Renderer, cube_face_rotations, scannet_intrinsics
from gem_occ_ros.data.scene import Scene
from gem_occ_ros.data.sequence import SequenceWriter
from gem_occ_ros.data.targets import PANO_TARGET, PERSPECTIVE_TARGET, Target, TargetSpec, build_target, target_grid
from gem_occ_ros.data.trajectory import _walk_grid, look_rotation, pano_viewpoints, trajectory
from gem_occ_ros.errors import InputError
from gem_occ_ros.types import Observation, ObservationGroup

__all__ = [
    "PANO_FACES",
    "SimFrame",
    "SimStats",
    "iter_frames",
    "make_scene",
    "pano_intrinsics",
    "random_views",
    "simulate",
]

PANO_FACES = ("front", "right", "back", "left", "up", "down")


def make_scene(scene: str, seed: int, *, floors: int = 1, rooms_per_side: int | None = None) -> Scene:
    """The procedural scene ``room`` or ``building`` (``floors`` 1 or 2, ``rooms_per_side`` 2..12 or the
    seed's own) for a seed."""
    if scene == "room":
        return make_room_scene(seed)
    if scene == "building":
        try:
            return make_building(seed, floors=floors, rooms_per_side=rooms_per_side)
        except ValueError as exc:  # floors or rooms_per_side out of range, named by make_building
            raise InputError(str(exc)) from exc
    raise InputError(f"scene must be 'room' or 'building', got {scene!r}")


def pano_intrinsics(size: int) -> np.ndarray:
    """K of a square 90-degree cube-face sub-camera."""
    f = size / 2.0
    return np.array([[f, 0.0, (size - 1) / 2.0], [0.0, f, (size - 1) / 2.0], [0.0, 0.0, 1.0]])


@dataclass
class SimFrame:
    """One simulated viewpoint.

    Attributes:
        index: Viewpoint index.
        observation: What a sensor would give (noisy when noise is on; stored pose may be perturbed).
        clean: (K, true T_world_cam, clean depth, clean labels) per camera.
        target: Target from clean depth, or None.
    """

    index: int
    observation: Observation | ObservationGroup
    clean: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]
    target: Target | None = None


@dataclass
class SimStats:
    """Wall-clock timings of a simulation run (seconds)."""

    frames: int = 0
    images: int = 0
    render_s: float = 0.0
    target_s: float = 0.0
    write_s: float = 0.0
    total_s: float = 0.0
    extra: dict = field(default_factory=dict)

    @property
    def render_fps(self) -> float:
        """Viewpoints rendered per second (rendering only)."""
        return self.frames / self.render_s if self.render_s > 0 else 0.0

    @property
    def total_fps(self) -> float:
        """Viewpoints per second end to end (render, noise, targets, PNG writing)."""
        return self.frames / self.total_s if self.total_s > 0 else 0.0

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return {
            "frames": self.frames,
            "images": self.images,
            "render_s": round(self.render_s, 3),
            "target_s": round(self.target_s, 3),
            "write_s": round(self.write_s, 3),
            "total_s": round(self.total_s, 3),
            "render_fps": round(self.render_fps, 2),
            "total_fps": round(self.total_fps, 2),
            **self.extra,
        }


def _sensor(
    renderer: Renderer,
    K: np.ndarray,
    T: np.ndarray,
    w: int,
    h: int,
    name: str,
    stamp: float,
    noise: NoiseConfig,
    rng: np.random.Generator,
) -> tuple[Observation, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    r = renderer.render(K, T, w, h, rng=rng)
    depth, sem, pose = r.depth, r.semantic, T
    if noise.enabled:
        depth = apply_depth_noise(r.depth, r.semantic, noise, rng)
        sem = apply_label_noise(r.semantic, noise, rng)
    obs = Observation(stamp=stamp, rgb=r.rgb, K=K, T_world_cam=pose, depth=depth, semantic=sem, camera=name)
    return obs, (K, T, r.depth, r.semantic)


def iter_frames(
    scene: Scene,
    seed: int,
    *,
    frames: int = 300,
    width: int = 320,
    height: int = 240,
    pano: bool = False,
    pano_size: int = 256,
    noise: str | NoiseConfig = "none",
    targets: bool = False,
    target_spec: TargetSpec | None = None,
    target_stride: int = 1,
    stats: SimStats | None = None,
    fps: float = 10.0,
) -> Iterator[SimFrame]:
    """Render a scene along its trajectory.

    Args:
        scene: The scene.
        seed: Seed of the trajectory and the sensor noise.
        frames: Number of viewpoints (perspective frames or panoramas).
        width: Perspective image width (ScanNet-like K scaled to it).
        height: Perspective image height.
        pano: Panoramas of 6 cube-face sub-cameras instead of perspective frames.
        pano_size: Side of a cube-face image.
        noise: Noise level name or config.
        targets: Build a target per viewpoint (every ``target_stride``-th).
        target_spec: Target volume (default: the paper's for the kind).
        target_stride: Build a target every this many viewpoints.
        stats: Timings are accumulated here.
        fps: Frame rate that sets the perspective stamps (panoramas are 1 s apart).
    """
    cfg = NoiseConfig.level(noise) if isinstance(noise, str) else noise
    rng = np.random.default_rng([seed, 11])
    spec = target_spec or (PANO_TARGET if pano else PERSPECTIVE_TARGET)
    st = stats if stats is not None else SimStats()
    renderer = Renderer(scene)
    if pano:
        poses = pano_viewpoints(scene, frames, seed)
        K = pano_intrinsics(pano_size)
    else:
        poses = trajectory(scene, frames, seed)
        K = scannet_intrinsics(width, height)
    for i, T in enumerate(poses):
        t0 = time.perf_counter()
        stamp = float(i) if pano else i / fps
        stored = apply_pose_noise(T, cfg, rng)
        if pano:
            yaw = float(np.arctan2(T[1, 2], T[0, 2]))
            rots = cube_face_rotations(yaw)
            obs, clean = [], []
            for face in PANO_FACES:
                Tf = np.eye(4)
                Tf[:3, :3] = rots[face]
                Tf[:3, 3] = T[:3, 3]
                o, c = _sensor(renderer, K, Tf, pano_size, pano_size, f"cam_{face}", stamp, cfg, rng)
                # Sub-cameras share one rig pose error.
                o.T_world_cam = stored @ np.linalg.inv(T) @ Tf
                obs.append(o)
                clean.append(c)
            observation: Observation | ObservationGroup = ObservationGroup(obs)
            st.images += 6
        else:
            o, c = _sensor(renderer, K, T, width, height, "camera", stamp, cfg, rng)
            o.T_world_cam = stored
            observation, clean = o, [c]
            st.images += 1
        t1 = time.perf_counter()
        st.render_s += t1 - t0
        tgt = None
        if targets and i % max(1, target_stride) == 0:
            grid = target_grid(T, spec)
            gt = scene.voxelize(grid=grid)
            tgt = build_target(gt.labels, grid, [(k, tc, d) for k, tc, d, _ in clean])
        st.target_s += time.perf_counter() - t1
        st.frames += 1
        yield SimFrame(i, observation, clean, tgt)


def random_views(
    scene: Scene,
    count: int,
    seed: int,
    *,
    width: int = 320,
    height: int = 240,
    noise: str | NoiseConfig = "none",
) -> list[Observation]:
    """Observations from random collision-free poses (eye height 1.1-1.8 m, random yaw, pitch 0-40 down).

    Meant for training the local predictor: more viewpoint diversity than one trajectory.
    """
    cfg = NoiseConfig.level(noise) if isinstance(noise, str) else noise
    rng = np.random.default_rng([seed, 13])
    renderer = Renderer(scene)
    K = scannet_intrinsics(width, height)
    storeys = sorted({r.lo[2] for r in scene.rooms if r.kind != "stairwell"})
    grids = [_walk_grid(scene, z) for z in storeys]
    cells = [np.argwhere(g.free) for g in grids]
    out = []
    for n in range(count):
        s = int(rng.integers(len(grids)))
        ij = cells[s][rng.integers(len(cells[s]))]
        xy = grids[s].xy(ij) + rng.uniform(-0.02, 0.02, 2)
        T = np.eye(4)
        T[:3, :3] = look_rotation(float(rng.uniform(-np.pi, np.pi)), float(np.deg2rad(rng.uniform(0, 40))))
        T[:3, 3] = (xy[0], xy[1], storeys[s] + rng.uniform(1.1, 1.8))
        o, _ = _sensor(renderer, K, T, width, height, "camera", float(n), cfg, rng)
        out.append(o)
    return out


def simulate(
    scene: str = "room",
    seed: int = 0,
    *,
    out: str | Path | None = None,
    frames: int | None = None,
    width: int = 320,
    height: int = 240,
    pano: bool = False,
    pano_size: int = 256,
    noise: str = "none",
    floors: int = 1,
    rooms_per_side: int | None = None,
    targets: bool = True,
    target_stride: int | None = None,
    gt_voxel: float = 0.05,
    picture: bool = True,
    overwrite: bool = False,
    progress: bool = False,
) -> Path:
    """Simulate a scene and write it as a HIOcc sequence.

    Args:
        scene: ``room`` or ``building``.
        seed: Seed (scene, trajectory and noise are a pure function of it).
        out: Output folder (default ``out/sim/{scene}_{seed}``).
        frames: Viewpoints (default 300 perspective frames, 40 panoramas).
        width: Perspective width (320 or 640 are ScanNet-like).
        height: Perspective height.
        pano: Write panoramic viewpoints (6 cube-face sub-cameras each).
        pano_size: Cube-face side in pixels.
        noise: ``none``, ``mild`` or ``strong``.
        floors: Storeys of a building (1 or 2).
        rooms_per_side: Rooms on each side of a building's corridor (2..12; default: the seed's 2 or 3).
        targets: Write per-viewpoint targets.
        target_stride: Target every n-th viewpoint (default 10 perspective, 1 panoramic).
        gt_voxel: Voxel size of the stored scene-level GT (exact GT at any size comes from ``scene.json``).
        picture: Also write ``overview.png`` (top-down semantics, room ids, camera path).
        overwrite: Allow writing into a non-empty folder.
        progress: Print a progress line.

    Returns:
        The sequence folder; timings are in ``meta.json`` under ``sim_stats``.
    """
    t_start = time.perf_counter()
    sc = make_scene(scene, seed, floors=floors, rooms_per_side=rooms_per_side)
    n = frames if frames is not None else (40 if pano else 300)
    if n < 1:
        raise InputError(f"frames must be at least 1, got {n}")
    if not pano and (width < 16 or height < 16):
        raise InputError(f"image size {width}x{height} is too small")
    stride = target_stride if target_stride is not None else (1 if pano else 10)
    spec = PANO_TARGET if pano else PERSPECTIVE_TARGET
    root = Path(out) if out is not None else Path("out/sim") / f"{scene}_{seed}"
    size = "" if rooms_per_side is None else f"r{rooms_per_side}"
    sid = f"sim_{scene}{'' if floors == 1 else floors}{size}_{seed}"
    extra = {
        "sim": {
            "scene": scene,
            "seed": seed,
            "floors": floors,
            "rooms_per_side": rooms_per_side,
            "frames": n,
            "width": width,
            "height": height,
            "pano": pano,
            "pano_size": pano_size,
            "noise": noise,
            "target_stride": stride,
        }
    }
    stats = SimStats()
    writer = SequenceWriter(
        root,
        kind="panoramic" if pano else "perspective",
        scene_id=sid,
        source="sim",
        target_spec=spec if targets else None,
        extra=extra,
        overwrite=overwrite,
    )
    if pano:
        writer.meta["cameras"] = [f"cam_{f}" for f in PANO_FACES]
    else:
        writer.meta["cameras"] = ["camera"]
    with writer:
        writer.set_scene(sc)
        scene_gt = sc.voxelize(gt_voxel)
        writer.set_scene_gt(scene_gt)
        writer.set_eval_grid(scene_gt.grid)
        gen = iter_frames(
            sc,
            seed,
            frames=n,
            width=width,
            height=height,
            pano=pano,
            pano_size=pano_size,
            noise=noise,
            targets=targets,
            target_spec=spec,
            target_stride=stride,
            stats=stats,
        )
        for f in gen:
            t0 = time.perf_counter()
            writer.add(f.observation, target=f.target)
            stats.write_s += time.perf_counter() - t0
            if progress and (f.index % 20 == 0 or f.index == n - 1):
                print(f"\r  frame {f.index + 1}/{n}  {stats.render_fps:.1f} frames/s rendering", end="", flush=True)
        if progress:
            print()
        stats.total_s = time.perf_counter() - t_start
        writer.meta["sim_stats"] = stats.to_dict()
    if picture:
        from gem_occ_ros.data.picture import overview_picture

        overview_picture(root, root / "overview.png")
    return root
