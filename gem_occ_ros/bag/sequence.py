"""HIOcc sequences as time steps for the bag tools: one Observation, or one ObservationGroup per pano stamp."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from gem_occ_ros.bag.reader import STORAGE_SUFFIXES
from gem_occ_ros.errors import DataError
from gem_occ_ros.types import Observation, ObservationGroup

__all__ = ["camera_names", "group_steps", "is_bag", "open_sequence", "scene_gt", "sequence_steps"]

Step = Observation | ObservationGroup


def is_bag(path: str | Path) -> bool:
    """True for a rosbag2 folder (metadata.yaml or storage files) or a storage file."""
    p = Path(path)
    if p.is_file():
        return p.suffix in STORAGE_SUFFIXES or p.suffix == ".bag"
    return p.is_dir() and (
        (p / "metadata.yaml").is_file() or any(c.suffix in STORAGE_SUFFIXES for c in p.iterdir() if c.is_file())
    )


def open_sequence(path: str | Path) -> Any:
    """``HIOccSequence.open(path)`` of the data layer.

    Raises:
        DataError: the path is not a sequence, or the data layer is not installed in this checkout.
    """
    try:
        from gem_occ_ros.data.sequence import HIOccSequence
    except ModuleNotFoundError as exc:
        if exc.name and exc.name.startswith("gem_occ_ros.data"):
            raise DataError(f"{path}: reading HIOcc sequences needs gem_occ_ros.data.sequence (not present)") from exc
        raise
    p = Path(path)
    if not p.exists():
        raise DataError(f"{p}: no such sequence")
    return HIOccSequence.open(p)


def sequence_steps(seq: Any) -> Iterator[Step]:
    """The time steps of an opened sequence (its viewpoints without reading targets)."""
    viewpoints = getattr(seq, "viewpoints", None)
    return group_steps(viewpoints(targets=False) if callable(viewpoints) else seq)


def group_steps(items: Iterable[Any]) -> Iterator[Step]:
    """Time steps of a sequence: groups pass through; consecutive observations with one stamp form a group.

    Items are Observations, ObservationGroups, or records holding one in ``.observation`` (HIOcc viewpoints).
    """
    pending: list[Observation] = []
    for record in items:
        item = getattr(record, "observation", record)
        if isinstance(item, ObservationGroup):
            if pending:
                yield _step(pending)
                pending = []
            yield item
            continue
        if not isinstance(item, Observation):
            raise DataError(f"sequence item: expected Observation or ObservationGroup, got {type(item).__name__}")
        if pending and (item.stamp != pending[0].stamp or item.camera in {o.camera for o in pending}):
            yield _step(pending)
            pending = []
        pending.append(item)
    if pending:
        yield _step(pending)


def _step(obs: list[Observation]) -> Step:
    return obs[0] if len(obs) == 1 else ObservationGroup(obs)


def camera_names(step: Step) -> list[str]:
    """Camera namespaces of one time step, in order."""
    return [o.camera for o in (step if isinstance(step, ObservationGroup) else [step])]


def scene_gt(seq: Any) -> Any | None:
    """The sequence's scene ground truth (``seq.scene_gt()``), or None when it has none."""
    fn = getattr(seq, "scene_gt", None)
    if not callable(fn):
        return None
    try:
        return fn()
    except (DataError, FileNotFoundError):
        return None
