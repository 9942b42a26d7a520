"""``gem-occ replay INPUT --out DIR``: the node's pipeline offline on a rosbag2 or a HIOcc sequence.

Topic flags are ``{camera}`` templates or literal topic names (see :mod:`gem_occ_ros.bag.inputs`); each topic's
message type comes from the bag. ``DIR`` receives ``map.gemocc``, ``summary.json`` and, unless ``--no-outputs``,
``outputs.mcap`` (the node's map outputs over message time, see :mod:`gem_occ_ros.bag.outputs`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Callable, Iterator
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from gem_occ_ros.bag.frames import TopicTemplates
from gem_occ_ros.bag.inputs import check_literals, flag_of, plan_inputs
from gem_occ_ros.bag.metrics import map_metrics
from gem_occ_ros.bag.outputs import OUTPUTS_FILE, OutputRecorder
from gem_occ_ros.bag.reader import BagReader
from gem_occ_ros.bag.replay import Replayer, ReplayReport, format_report
from gem_occ_ros.bag.sequence import camera_names, is_bag, open_sequence, scene_gt, sequence_steps
from gem_occ_ros.config import MapperConfig
from gem_occ_ros.data.metrics import json_safe
from gem_occ_ros.data.sequence import HIOccSequence
from gem_occ_ros.errors import DataError
from gem_occ_ros.eval.evaluate import evaluate_map, sequence_scene
from gem_occ_ros.eval.online import OnlineEvaluator, step_views
from gem_occ_ros.sync import INPUT_ORDER
from gem_occ_ros.types import Observation, ObservationGroup

__all__ = ["add_arguments", "main", "run_replay"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``gem-occ replay``."""
    parser.add_argument("input", help="rosbag2 (folder, .mcap or .db3) or HIOcc sequence folder")
    parser.add_argument("--out", required=True, help="output folder (map.gemocc, summary.json, outputs.mcap)")
    parser.add_argument("--config", help="ROS 2 parameters file (default: built-in defaults = config/gem_occ.yaml)")
    parser.add_argument(
        "--camera",
        action="append",
        metavar="NS",
        help="camera namespace (repeatable; default: the config's cameras, or those found in the bag)",
    )
    parser.add_argument(
        "--pose-source",
        choices=("topic", "odom", "tf"),
        help="override the config's pose_source (a pose topic's type in the bag decides between topic and odom)",
    )
    parser.add_argument("--map-frame", metavar="FRAME", help="override the config's map_frame (e.g. world, odom)")
    parser.add_argument(
        "--gt",
        metavar="SEQ_DIR",
        help="HIOcc sequence whose scene ground truth scores the map (a sequence input scores itself); "
        "summary.json then holds the surface scores, progress AUC and revisit consistency",
    )
    topics = parser.add_argument_group(
        "topic names: a {camera} template (one topic per camera namespace) or a literal topic name (one camera)"
    )
    defaults = TopicTemplates()
    for stream in INPUT_ORDER:
        topics.add_argument(flag_of(stream), default=getattr(defaults, stream), metavar="TOPIC")
    topics.add_argument("--tf-topic", default="/tf", metavar="TOPIC", help="dynamic transforms (default /tf)")
    topics.add_argument(
        "--tf-static-topic", default="/tf_static", metavar="TOPIC", help="static transforms (default /tf_static)"
    )
    parser.add_argument("--no-outputs", action="store_true", help=f"do not write {OUTPUTS_FILE}")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _config(args: argparse.Namespace) -> MapperConfig:
    """The configuration with the command line's overrides (a copy: the loaded one is never changed)."""
    cfg = MapperConfig.from_yaml(args.config) if args.config else MapperConfig()
    changes: dict[str, Any] = {}
    if args.camera:
        changes["cameras"] = list(args.camera)
    if args.pose_source:
        changes["pose_source"] = args.pose_source
    if args.map_frame:
        changes["map_frame"] = args.map_frame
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


def _bag_config(
    input_path: str | Path,
    cfg: MapperConfig,
    templates: TopicTemplates,
    *,
    cameras_given: bool,
    tf_topics: tuple[str, str],
    warn: Callable[[str], None],
) -> MapperConfig:
    """``cfg`` with the cameras and pose source the bag's topics call for (a copy when anything changes)."""
    with BagReader(input_path, warn=lambda _m: None) as bag:  # the replay reads it again and warns then
        topics = dict(bag.topics)
    plan = plan_inputs(
        str(input_path),
        topics,
        cameras=cfg.cameras,
        pose_source=cfg.pose_source,
        templates=templates,
        cameras_given=cameras_given,
        tf_topics=tf_topics,
    )
    for note in plan.notes:
        warn(note)
    changes: dict[str, Any] = {}
    if plan.cameras != list(cfg.cameras):
        changes["cameras"] = plan.cameras
    if plan.pose_source != cfg.pose_source:
        changes["pose_source"] = plan.pose_source
    return dataclasses.replace(cfg, **changes) if changes else cfg


def _recorder(out: Path, replayer: Replayer) -> OutputRecorder:
    out.mkdir(parents=True, exist_ok=True)
    # Like map.gemocc and summary.json, the outputs of an earlier replay into the same folder are replaced.
    (out / OUTPUTS_FILE).unlink(missing_ok=True)
    return OutputRecorder(out / OUTPUTS_FILE, replayer.pipeline)


def run_replay(
    input_path: str | Path,
    out: str | Path,
    *,
    config: MapperConfig | None = None,
    templates: TopicTemplates | None = None,
    gt_sequence: str | Path | None = None,
    cameras_given: bool = False,
    progress: bool = True,
    warn: Callable[[str], None] | None = None,
    tf_topic: str = "/tf",
    tf_static_topic: str = "/tf_static",
    outputs: bool = True,
) -> ReplayReport:
    """Replay ``input_path`` into a fresh map; write ``out/map.gemocc``, ``out/summary.json`` and
    ``out/outputs.mcap`` (unless ``outputs`` is False).

    Raises:
        DataError: unreadable input; topics that do not match the bag (the message lists the bag's topics);
            or, after writing the files, when the input ended early (damaged bag).
    """
    cfg = config or MapperConfig()
    templates = templates or TopicTemplates()
    say: Callable[[str], None] = warn or (lambda m: print(f"gem-occ replay: {m}", file=sys.stderr))
    out = Path(out)
    gt = None
    gt_seq = open_sequence(gt_sequence) if gt_sequence is not None else None
    online: OnlineEvaluator | None = None
    with ExitStack() as stack:
        if is_bag(input_path):
            cfg = _bag_config(
                input_path,
                cfg,
                templates,
                cameras_given=cameras_given,
                tf_topics=(tf_topic, tf_static_topic),
                warn=say,
            )
            replayer = Replayer(
                cfg,
                templates=templates,
                progress=progress,
                warn=say,
                tf_topic=tf_topic,
                tf_static_topic=tf_static_topic,
            )
            if outputs:
                replayer.outputs = stack.enter_context(_recorder(out, replayer))
            online = _online(replayer, gt_seq)
            report = replayer.run_bag(input_path)
        else:
            seq = open_sequence(input_path)
            steps = sequence_steps(seq)
            first = next(steps, None)
            if first is None:
                raise DataError(f"{input_path}: the sequence has no frames")
            cams = camera_names(first)
            check_literals(templates, cams)
            if cams != list(cfg.cameras):
                cfg = dataclasses.replace(cfg, cameras=cams)
            replayer = Replayer(cfg, templates=templates, progress=progress, warn=say)
            if outputs:
                replayer.outputs = stack.enter_context(_recorder(out, replayer))
            if gt_seq is None and scene_gt(seq) is not None:
                gt_seq = seq
            online = _online(replayer, gt_seq)
            total = len(seq) // max(1, len(cams)) if hasattr(seq, "__len__") else None

            def all_steps() -> Iterator[Observation | ObservationGroup]:
                yield first
                yield from steps

            report = replayer.run_steps(all_steps(), total=total)
            report.input = str(input_path)
    if gt_seq is not None:
        gt = scene_gt(gt_seq)
        if gt is None:
            raise DataError(f"{gt_seq.root}: the sequence has no scene ground truth")
    out.mkdir(parents=True, exist_ok=True)
    map_path = out / "map.gemocc"
    replayer.pipeline.save(map_path)
    report.map = str(map_path)
    if replayer.outputs is not None:
        report.outputs = str(replayer.outputs.path)
    if gt is not None and gt_seq is not None:
        with replayer.pipeline.locked_mapper() as m:
            report.metrics = map_metrics(m, gt, sequence=gt_seq)
            if online is not None:
                report.metrics["surface"] = evaluate_map(m, online.target(), latency=False)
                report.metrics["online"] = online.finish().to_dict()
    (out / "summary.json").write_text(json.dumps(json_safe(report.to_dict()), indent=2) + "\n")
    return report


def _online(replayer: Replayer, gt_seq: HIOccSequence | None) -> OnlineEvaluator | None:
    """An evaluator of the map while it is built, hooked to the replay's time steps (None without GT).

    Time step ``i`` of the input is viewpoint ``i`` of ``gt_seq``; its stored depth says what the step saw,
    within the range the map reads (``mapper.max_range``).
    """
    if gt_seq is None or not gt_seq.has_scene_gt():
        return None
    max_range = replayer.pipeline.config.mapper.max_range
    ev = OnlineEvaluator(sequence_scene(gt_seq), len(gt_seq))

    def step(index: int) -> None:
        if index >= len(gt_seq):
            return
        views = step_views(gt_seq.viewpoint(index, target=False).observation, max_range=max_range)
        ev.observe(index, views)
        if ev.due(index):
            with replayer.pipeline.locked_mapper() as m:
                ev.checkpoint(m, index)

    replayer.on_step = step
    return ev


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
        tf_topic=args.tf_topic,
        tf_static_topic=args.tf_static_topic,
        outputs=not args.no_outputs,
    )
    print(f"replay: {format_report(report)}")
    written = [Path(args.out) / "map.gemocc", Path(args.out) / "summary.json"]
    if report.outputs:
        written.append(Path(report.outputs))
    print(f"wrote {', '.join(str(p) for p in written)}")
    if report.error:
        raise DataError(f"{report.error}; the map of the {report.frames} frame(s) before it was written")
    if report.frames == 0:
        hint = (
            "check --map-frame and the TF topics (the warnings above name the frames TF knows)"
            if "no_tf" in report.drops
            else "check the camera names and topic flags"
        )
        raise DataError(f"{args.input}: no frame was integrated (drops: {report.drops or 'none'}); {hint}")
    return 0
