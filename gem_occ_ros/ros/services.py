"""Service handlers of ``gem_occ_node``: query_occupancy, save_map, load_map, reset.

Each handler fills the response: a refused request answers ``success=False`` with a message saying why
(size limit, bad resolution, frame without a transform, path outside ``map_dir``). The node registers them
through :func:`service_callback`, which turns anything else a handler raises (a bug, an exhausted resource)
into ``success=False`` naming the error, logged with its traceback: a failing request never takes the node,
or the map it holds, down.
"""

from __future__ import annotations

import array
import operator
import time
import traceback
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

import msg_adapters as ma
from gem_occ_interfaces.srv import LoadMap, QueryOccupancy, SaveMap
from gem_occ_ros.errors import GemOccError, InputError
from gem_occ_ros.map_paths import resolve_map_path
from gem_occ_ros.pipeline import MappingPipeline
from gem_occ_ros.pipeline.query_gate import QueryGate

if TYPE_CHECKING:
    from rclpy.impl.rcutils_logger import RcutilsLogger
    from std_srvs.srv import Trigger

__all__ = ["MapServices", "resolve_map_path", "service_callback"]

_XYZ = operator.attrgetter("x", "y", "z")


def _describe(exc: BaseException) -> str:
    return str(exc) if isinstance(exc, (GemOccError, OSError)) else f"{type(exc).__name__}: {exc}"


def service_callback(name: str, handler: Callable[[Any, Any], Any], logger: RcutilsLogger) -> Callable[[Any, Any], Any]:
    """``handler(request, response)`` as a service callback that always answers.

    An exception the handler lets through (other than the refusals it answers itself) is logged at error
    level with its traceback, and the response goes out with ``success=False`` and a message naming the
    service and the error, its data fields emptied. The executor never sees the exception, so the node keeps
    spinning with its map as it was.

    Args:
        name: Service name for the messages (``query_occupancy``).
        handler: Fills and returns the response.
        logger: rclpy logger (``error``).
    """

    def callback(request: Any, response: Any) -> Any:
        try:
            return handler(request, response)
        except Exception as exc:
            detail = f"{type(exc).__name__}: {exc}"
            logger.error(
                f"{name}: internal error, answered success=false (the node keeps running): {detail}\n"
                + "".join(traceback.format_exception(exc)).rstrip()
            )
            if hasattr(response, "state"):
                _clear_query(response)
            response.success = False
            response.message = f"{name} failed (internal error) {detail}"
            return response

    callback.__name__ = callback.__qualname__ = f"{name}_callback"
    return callback


def _clear_query(res: QueryOccupancy.Response) -> None:
    res.grid_shape = np.zeros(3, dtype=np.uint32)
    res.state, res.label, res.p_occ, res.label_prob = _u8([]), _u8([]), _f32([]), _f32([])


def _point_count(req: QueryOccupancy.Request) -> int:
    """Points the request asks for, given as ``points`` or packed in ``points_xyz`` (not both)."""
    n_msg, n_packed = len(req.points), len(req.points_xyz)
    if n_msg and n_packed:
        raise InputError(
            f"points ({n_msg}) and points_xyz ({n_packed} values): give the points in one of the two, not both"
        )
    if n_packed % 3:
        raise InputError(f"points_xyz: {n_packed} values is not a multiple of 3 (x, y, z of each point)")
    return n_msg or n_packed // 3


def _count(n: int) -> str:
    """``n`` in full, or its order of magnitude when it is astronomical (box counts are exact big ints)."""
    return str(n) if n < 10**12 else f"~1e{len(str(n)) - 1}"


def _u8(values: npt.ArrayLike) -> array.array[int]:
    out = array.array("B")
    out.frombytes(np.ascontiguousarray(values, dtype=np.uint8).tobytes())
    return out


def _f32(values: npt.ArrayLike) -> array.array[float]:
    out = array.array("f")
    out.frombytes(np.ascontiguousarray(values, dtype=np.float32).tobytes())
    return out


class MapServices:
    """The map services over one pipeline.

    Args:
        pipeline: The node's pipeline.
        map_dir: Folder of save_map / load_map.
        max_query_cells: Largest number of points or box cells one query may ask for.
        gate: The line queries wait in for the map (checked requests only: a refused one never waits).
        logger: rclpy logger (info / warning).
    """

    def __init__(
        self,
        pipeline: MappingPipeline,
        *,
        map_dir: Path,
        max_query_cells: int,
        gate: QueryGate,
        logger: RcutilsLogger,
    ) -> None:
        self.pipeline = pipeline
        self.map_dir = map_dir
        self.max_query_cells = max_query_cells
        self.gate = gate
        self.log = logger
        self.query_latencies: list[float] = []
        self.query_parts: deque[dict[str, float]] = deque(maxlen=20)
        """Per recent answered query (the last 20), ms of its parts: ``convert`` (request points to numpy),
        ``wait`` (its turn in the line), ``map`` (the map's answer, a wait for the frame in flight included when
        there is no read view), ``fill`` (the response arrays). rclpy's (de)serialization is outside the handler."""

    # ------------------------------------------------------------------ query
    def query(self, req: QueryOccupancy.Request, res: QueryOccupancy.Response) -> QueryOccupancy.Response:
        """Points (or, when none, the box) in ``req.header.frame_id``; refused beyond ``max_query_cells``."""
        t0 = time.perf_counter()
        try:
            self._query(req, res)
            res.success = True
        except GemOccError as exc:
            res.success, res.message = False, str(exc)
            _clear_query(res)
        finally:
            self.query_latencies.append(time.perf_counter() - t0)
            del self.query_latencies[:-200]
        return res

    def _query(self, req: QueryOccupancy.Request, res: QueryOccupancy.Response) -> None:
        frame = str(req.header.frame_id)
        stamp = ma.stamp_to_ns(req.header.stamp)
        t0 = time.perf_counter()
        n = _point_count(req)
        if n:
            if n > self.max_query_cells:
                raise InputError(f"{n} points exceed the limit of {self.max_query_cells} (node.max_query_cells)")
            if req.points:
                pts = np.array(list(map(_XYZ, req.points)), dtype=np.float64).reshape(-1, 3)
            else:
                pts = np.asarray(req.points_xyz, dtype=np.float64).reshape(-1, 3)
            if not np.all(np.isfinite(pts)):
                raise InputError("points: contain NaN or inf")
            t1 = time.perf_counter()
            with self.gate.turn():
                t2 = time.perf_counter()
                r = self.pipeline.query(pts, frame_id=frame, stamp_ns=stamp)
            res.grid_shape = np.zeros(3, dtype=np.uint32)
            res.message = f"{n} points"
        else:
            lo = np.array([req.bbox_min.x, req.bbox_min.y, req.bbox_min.z])
            hi = np.array([req.bbox_max.x, req.bbox_max.y, req.bbox_max.z])
            resolution = float(req.resolution)
            if not (np.isfinite(resolution) and resolution > 0):
                raise InputError(f"resolution: must be > 0 for a box query, got {resolution}")
            cells = self.pipeline.box_cells(lo, hi, resolution)  # checked before anything is allocated
            if cells > self.max_query_cells:
                raise InputError(
                    f"box of {_count(cells)} cells at {resolution} m exceeds the limit of {self.max_query_cells} "
                    "(node.max_query_cells): use a coarser resolution or a smaller box"
                )
            t1 = time.perf_counter()
            with self.gate.turn():
                t2 = time.perf_counter()
                shape, r = self.pipeline.query_box(lo, hi, resolution, frame_id=frame, stamp_ns=stamp)
            res.grid_shape = np.asarray(shape, dtype=np.uint32)
            res.message = f"box {shape[0]}x{shape[1]}x{shape[2]} at {resolution:g} m"
        t3 = time.perf_counter()
        res.state, res.label = _u8(r.state), _u8(r.label)
        res.p_occ, res.label_prob = _f32(r.p_occ), _f32(r.label_prob)
        t4 = time.perf_counter()
        self.query_parts.append(
            {"convert": 1e3 * (t1 - t0), "wait": 1e3 * (t2 - t1), "map": 1e3 * (t3 - t2), "fill": 1e3 * (t4 - t3)}
        )

    def query_parts_mean(self) -> dict[str, float]:
        """Mean ms of each part of the recent answered queries (see :attr:`query_parts`); empty before any."""
        parts = list(self.query_parts)
        if not parts:
            return {}
        return {k: sum(p[k] for p in parts) / len(parts) for k in parts[0]}

    def query_parts_slowest(self) -> dict[str, float]:
        """The parts (ms) of the slowest of the recent answered queries: where a query's tail goes; empty before
        any."""
        parts = list(self.query_parts)
        return max(parts, key=lambda p: sum(p.values())) if parts else {}

    # -------------------------------------------------------------- save/load
    def save_to(self, full: Path) -> None:
        """Save to ``full`` (the core writes atomically: never a half-written file under the final name)."""
        full.parent.mkdir(parents=True, exist_ok=True)
        self.pipeline.save(full)

    def save(self, req: SaveMap.Request, res: SaveMap.Response) -> SaveMap.Response:
        """save_map: ``req.path`` under map_dir."""
        try:
            full = resolve_map_path(self.map_dir, req.path)
            self.save_to(full)
        except Exception as exc:  # a service answers; it never takes the node down
            res.success, res.message = False, f"save_map failed: {_describe(exc)}"
            self.log.warning(res.message)
            return res
        st = self.pipeline.stats()
        res.success, res.message = True, f"saved {st.num_gaussians} Gaussians to {full}"
        self.log.info(res.message)
        return res

    def load(self, req: LoadMap.Request, res: LoadMap.Response) -> LoadMap.Response:
        """load_map: ``req.path`` under map_dir; a bad file keeps the current map."""
        try:
            full = resolve_map_path(self.map_dir, req.path)
            if not full.is_file():
                raise InputError(f"path: {full} does not exist")
            self.pipeline.load(full)
        except Exception as exc:  # whatever a bad file raises, the current map stays
            res.success, res.message = False, f"load_map failed, the current map is kept: {_describe(exc)}"
            self.log.warning(res.message)
            return res
        st = self.pipeline.stats()
        res.success, res.message = True, f"loaded {st.num_gaussians} Gaussians from {full}"
        self.log.info(res.message)
        return res

    def reset(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        """reset (std_srvs/Trigger): empty the map."""
        try:
            self.pipeline.reset()
        except GemOccError as exc:
            res.success, res.message = False, f"reset failed: {exc}"
            return res
        res.success, res.message = True, "map cleared"
        self.log.info("reset: map cleared")
        return res
