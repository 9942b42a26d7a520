"""``gem-occ replay INPUT --out DIR``: the node's pipeline offline on a rosbag2 or a HIOcc sequence."""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from gem_occ_ros.bag.frames import TopicTemplates
from gem_occ_ros.bag.metrics import map_metrics
from gem_occ_ros.bag.reader import BagReader
from gem_occ_ros.bag.replay import Replayer, ReplayReport, format_report
from gem_occ_ros.bag.sequence import camera_names, is_bag, open_sequence, scene_gt, sequence_steps
from gem_occ_ros.config import MapperConfig
from gem_occ_ros.data.metrics import json_safe
from gem_occ_ros.errors import DataError
from gem_occ_ros.sync import INPUT_ORDER
from gem_occ_ros.types import Observation, ObservationGroup

__all__ = ["add_arguments", "main", "run_replay"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``gem-occ replay``."""
    parser.add_argument("input", help="rosbag2 (folder, .mcap or .db3) or HIOcc sequence folder")
    parser.add_argument("--out", required=True, help="output folder (map.gemocc, summary.json)")
    parser.add_argument("--config", help="ROS 2 parameters file (default: built-in defaults = config/gem_occ.yaml)")
    parser.add_argument(
        "--camera",
        action="append",
        metavar="NS",
        help="camera namespace (repeatable; default: the config's cameras, or those found in the bag)",
    )
    parser.add_argument("--pose-source", choices=("topic", "tf"), help="override the config's pose_source")
    parser.add_argument("--gt", metavar="SEQ_DIR", help="HIOcc sequence whose scene ground truth scores the map")
    topics = parser.add_argument_group("topic names ({camera} = the camera namespace)")
    defaults = TopicTemplates()
    for stream in INPUT_ORDER:
        topics.add_argument(
            f"--{stream.replace('_', '-')}-topic", default=getattr(defaults, stream), metavar="TEMPLATE"
        )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _config(args: argparse.Namespace) -> MapperConfig:
    cfg = MapperConfig.from_yaml(args.config) if args.config else MapperConfig()
    changes: dict[str, Any] = {}
    if args.camera:
        changes["cameras"] = list(args.camera)
    if args.pose_source:
        changes["pose_source"] = args.pose_source
    if changes:
        cfg = dataclasses.replace(cfg, **changes)
        cfg.validate()
    return cfg


def _templates(args: argparse.Namespace) -> TopicTemplates:
    return TopicTemplates(
        image=args.image_topic,
        camera_info=args.camera_info_topic,
        depth=args.depth_topic,
        semantic=args.semantic_topic,
        pose=args.pose_topic,
    )


def _bag_cameras(path: str, templates: TopicTemplates) -> list[str]:
    """Camera namespaces whose image topic (by the template) is in the bag."""
    pattern = re.escape(templates.image if templates.image.startswith("/") else f"/{templates.image}")
    rx = re.compile("^" + pattern.replace(re.escape("{camera}"), "(.+)") + "$")
    with BagReader(path, warn=lambda _m: None) as bag:
        found = [
            m.group(1) for t, i in bag.topics.items() if i.msgtype == "sensor_msgs/msg/Image" and (m := rx.match(t))
        ]
    return sorted(c for c in found if not c.startswith("/"))


def run_replay(
    input_path: str | Path,
    out: str | Path,
    *,
    config: MapperConfig | None = None,
    templates: TopicTemplates | None = None,
    gt_sequence: str | Path | None = None,
    cameras_given: bool = False,
    progress: bool = True,
    warn: Any = None,
) -> ReplayReport:
    """Replay ``input_path`` into a fresh map; write ``out/map.gemocc`` and ``out/summary.json``.

    Raises:
        DataError: unreadable input; or, after writing both files, when the input ended early (damaged bag).
    """
    cfg = config or MapperConfig()
    templates = templates or TopicTemplates()
    warn = warn or (lambda m: print(f"gem-occ replay: {m}", file=sys.stderr))
    out = Path(out)
    gt = None
    gt_seq = None
    if is_bag(input_path):
        if not cameras_given:
            found = _bag_cameras(str(input_path), templates)
            if found and not set(cfg.cameras) <= set(found):
                warn(f"cameras {cfg.cameras} have no image topic in the bag; using {found} found in it")
                cfg = dataclasses.replace(cfg, cameras=found)
        replayer = Replayer(cfg, templates=templates, progress=progress, warn=warn)
        report = replayer.run_bag(input_path)
    else:
        seq = open_sequence(input_path)
        steps = sequence_steps(seq)
        first = next(steps, None)
        if first is None:
            raise DataError(f"{input_path}: the sequence has no frames")
        cams = camera_names(first)
        if cams != list(cfg.cameras):
            cfg = dataclasses.replace(cfg, cameras=cams)
        replayer = Replayer(cfg, templates=templates, progress=progress, warn=warn)
        total = len(seq) // max(1, len(cams)) if hasattr(seq, "__len__") else None

        def all_steps() -> Iterator[Observation | ObservationGroup]:
            yield first
            yield from steps

        report = replayer.run_steps(all_steps(), total=total)
        report.input = str(input_path)
        gt, gt_seq = scene_gt(seq), seq
    if gt_sequence is not None:
        gt_seq = open_sequence(gt_sequence)
        gt = scene_gt(gt_seq)
        if gt is None:
            raise DataError(f"{gt_sequence}: the sequence has no scene ground truth")
    out.mkdir(parents=True, exist_ok=True)
    map_path = out / "map.gemocc"
    replayer.pipeline.save(map_path)
    report.map = str(map_path)
    if gt is not None:
        with replayer.pipeline.locked_mapper() as m:
            report.metrics = map_metrics(m, gt, sequence=gt_seq)
    (out / "summary.json").write_text(json.dumps(json_safe(report.to_dict()), indent=2) + "\n")
    return report


def main(args: argparse.Namespace) -> int:
    """Run ``gem-occ replay``."""
    report = run_replay(
        args.input,
        args.out,
        config=_config(args),
        templates=_templates(args),
        gt_sequence=args.gt,
        cameras_given=bool(args.camera),
        progress=not args.no_progress,
    )
    print(f"replay: {format_report(report)}")
    print(f"wrote {Path(args.out) / 'map.gemocc'} and {Path(args.out) / 'summary.json'}")
    if report.error:
        raise DataError(f"{report.error}; the map of the {report.frames} frame(s) before it was written")
    if report.frames == 0:
        raise DataError(
            f"{args.input}: no frame was integrated (drops: {report.drops or 'none'}); "
            "check the camera names and topic flags"
        )
    return 0
