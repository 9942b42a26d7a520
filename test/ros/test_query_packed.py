"""query_occupancy with the points packed in ``points_xyz``: the same answers as ``geometry_msgs/Point[]``,
and a malformed packed request refused with the reason, through the node's service handler."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, cast

import numpy as np
import pytest

from gem_occ_interfaces.srv import QueryOccupancy
from gem_occ_ros.bench.room import evidence_from_frame, room_sequence
from gem_occ_ros.config import MapperConfig
from gem_occ_ros.mapper import Mapper
from gem_occ_ros.pipeline import MappingPipeline
from gem_occ_ros.pipeline.query_gate import QueryGate
from gem_occ_ros.predictor.oracle import OraclePredictor
from gem_occ_ros.ros.client import GemOccClient
from gem_occ_ros.ros.services import MapServices

if TYPE_CHECKING:
    from rclpy.impl.rcutils_logger import RcutilsLogger

FIELDS = ("state", "label", "p_occ", "label_prob")


class _Log:
    def info(self, m: str) -> None:
        pass

    warning = error = info


@pytest.fixture(scope="module")
def services(tmp_path_factory: pytest.TempPathFactory) -> MapServices:
    cfg = MapperConfig()
    mapper = Mapper(cfg, predictor=OraclePredictor())
    for f in room_sequence(n_frames=4, width=96, height=72):
        mapper.integrate_evidence([evidence_from_frame(f)])
    pipeline = MappingPipeline(cfg, mapper=mapper, realtime=False)
    return MapServices(
        pipeline,
        map_dir=Path(tmp_path_factory.mktemp("maps")),
        max_query_cells=5000,
        gate=QueryGate(max_waiting=4, max_wait=10.0),
        logger=cast("RcutilsLogger", _Log()),
    )


def _ask(services: MapServices, req: QueryOccupancy.Request) -> QueryOccupancy.Response:
    return services.query(req, QueryOccupancy.Response())


def test_packed_points_answer_as_point_objects(services: MapServices) -> None:
    rng = np.random.default_rng(0)
    pts = np.concatenate([rng.uniform([-0.5, -0.5, -0.2], [5.5, 4.5, 3.0], (1500, 3)), np.zeros((1, 3))])
    packed = _ask(services, GemOccClient.points_request(pts))
    objects = _ask(services, GemOccClient.points_request(pts, packed=False))
    assert packed.success and objects.success, (packed.message, objects.message)
    assert packed.message == objects.message == f"{len(pts)} points"
    states = np.asarray(packed.state)
    assert len(states) == len(pts) and {0, 1, 2} <= set(states.tolist())  # the room is mapped: all three states
    for f in FIELDS:
        np.testing.assert_array_equal(np.asarray(getattr(packed, f)), np.asarray(getattr(objects, f)), err_msg=f)


@pytest.mark.parametrize(
    ("xyz", "words"),
    [
        ([0.0, 1.0], "not a multiple of 3"),
        ([0.0, 1.0, float("nan")], "NaN"),
        ([0.0, 0.0, 0.0] * 5001, "node.max_query_cells"),
    ],
)
def test_malformed_packed_points_are_refused_naming_the_problem(services: MapServices, xyz, words) -> None:
    req = QueryOccupancy.Request()
    req.points_xyz = xyz
    res = _ask(services, req)
    assert not res.success and words in res.message and len(res.state) == 0


def test_points_in_both_fields_are_refused(services: MapServices) -> None:
    req = GemOccClient.points_request(np.zeros((2, 3)), packed=False)
    req.points_xyz = [1.0, 2.0, 3.0]
    res = _ask(services, req)
    assert not res.success and "not both" in res.message and len(res.state) == 0
