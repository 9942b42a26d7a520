"""Which topics of a bag feed the pipeline: topic flags (templates or literal names) matched against the bag.

A topic flag is a ``{camera}`` template (``{camera}/image``: one topic per camera namespace, the namespaces
found in the bag) or a literal topic name (``/camera/color/image_raw/compressed``: the single camera's topic).
Every topic's message type comes from the bag and must be one the pipeline converts (:data:`ACCEPTED_TYPES`);
the pose topic's type also decides ``pose_source`` (PoseStamped: topic, Odometry: odom). Whatever does not
match is one :class:`~gem_occ_ros.errors.DataError` naming the flag, what it expected and what the bag has.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

from gem_occ_ros.bag.frames import CameraTopics, TopicTemplates
from gem_occ_ros.bag.records import TopicInfo
from gem_occ_ros.errors import DataError
from gem_occ_ros.sync import INPUT_ORDER, OPTIONAL_STREAMS

__all__ = [
    "ACCEPTED_TYPES",
    "COMPRESSED_IMAGE",
    "IMAGE",
    "ODOMETRY",
    "POSE_SOURCE_OF_TYPE",
    "POSE_STAMPED",
    "InputPlan",
    "check_literals",
    "flag_of",
    "is_template",
    "plan_inputs",
]

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
ODOMETRY = "nav_msgs/msg/Odometry"

ACCEPTED_TYPES: dict[str, tuple[str, ...]] = {
    "image": (IMAGE, COMPRESSED_IMAGE),
    "camera_info": ("sensor_msgs/msg/CameraInfo",),
    "depth": (IMAGE, COMPRESSED_IMAGE),
    "semantic": (IMAGE, COMPRESSED_IMAGE),
    "pose": (POSE_STAMPED, ODOMETRY),
}
"""Message types each camera stream takes (msg_adapters converts both image kinds; depth as compressedDepth)."""

POSE_SOURCE_OF_TYPE = {POSE_STAMPED: "topic", ODOMETRY: "odom"}
"""The ``pose_source`` a pose topic of this type needs."""

_PLACEHOLDERS = ("{camera}", "{camera_id}")


def flag_of(stream: str) -> str:
    """The ``gem-occ replay`` option of a stream (``camera_info`` -> ``--camera-info-topic``)."""
    return f"--{stream.replace('_', '-')}-topic"


def is_template(topic: str) -> bool:
    """True when ``topic`` names one topic per camera (holds ``{camera}`` or ``{camera_id}``)."""
    return any(p in topic for p in _PLACEHOLDERS)


def _absolute(topic: str) -> str:
    return topic if topic.startswith("/") else f"/{topic}"


def _template_regex(template: str) -> re.Pattern[str]:
    """Matches the topics of ``template``; group ``camera`` (or ``camera_id``) is the namespace."""
    parts = re.split(r"(\{camera\}|\{camera_id\})", _absolute(template))
    out, seen = [], set()
    for p in parts:
        if p in _PLACEHOLDERS:
            name = p[1:-1]
            if name in seen:
                out.append(f"(?P={name})")  # the same namespace each time it appears
            else:
                out.append(f"(?P<{name}>{'.+' if name == 'camera' else '[^/]+'})")
                seen.add(name)
        else:
            out.append(re.escape(p))
    return re.compile("^" + "".join(out) + "$")


def _literal_streams(templates: TopicTemplates) -> list[str]:
    return [s for s in INPUT_ORDER if not is_template(getattr(templates, s))]


def check_literals(templates: TopicTemplates, cameras: Sequence[str]) -> None:
    """A literal topic name feeds one camera: with several cameras it is an error naming the flag.

    Raises:
        DataError: a topic flag is a literal name while ``cameras`` has more than one namespace.
    """
    literal = _literal_streams(templates)
    if literal and len(cameras) > 1:
        flags = ", ".join(f"{flag_of(s)} {getattr(templates, s)}" for s in literal)
        raise DataError(
            f"{flags}: a literal topic name feeds a single camera, but the cameras are {list(cameras)}; "
            "give a {camera} template (e.g. {camera}/image) or one --camera"
        )


def _describe(topics: Mapping[str, TopicInfo]) -> str:
    return ", ".join(f"{t} ({i.msgtype})" for t, i in sorted(topics.items())) or "no topics"


def _types_text(stream: str) -> str:
    return " or ".join(ACCEPTED_TYPES[stream])


@dataclass
class InputPlan:
    """What a replay reads from a bag.

    Attributes:
        cameras: Camera namespaces of the replay (those found in the bag when the configured ones are not).
        pose_source: ``topic``, ``odom`` or ``tf``, as the bag's pose topic type requires.
        topics: Resolved topic names per camera.
        notes: One line per decision taken from the bag (cameras found, pose_source changed).
    """

    cameras: list[str]
    pose_source: str
    topics: dict[str, CameraTopics]
    notes: list[str] = field(default_factory=list)


def _found_cameras(topics: Mapping[str, TopicInfo], template: str) -> list[str]:
    rx = _template_regex(template)
    found = set()
    for name, info in topics.items():
        if info.msgtype in ACCEPTED_TYPES["image"] and (m := rx.match(name)):
            cam = m.groupdict().get("camera") or m.groupdict().get("camera_id") or ""
            if cam and not cam.startswith("/"):
                found.add(cam)
    return sorted(found)


def _no_image_message(path: str, topics: Mapping[str, TopicInfo], wanted: Iterable[str]) -> str:
    images = {
        t: i
        for t, i in topics.items()
        if i.msgtype in ACCEPTED_TYPES["image"] and not t.endswith("/compressedDepth")  # image_transport's depth
    }
    expected = f"--image-topic expected {', '.join(sorted(wanted))} ({_types_text('image')})"
    if not images:
        return f"{path}: the bag has no image topic ({expected}); its topics: {_describe(topics)}"
    return (
        f"{path}: {expected}, not in the bag; its image topics: {_describe(images)} (name one with --image-topic); "
        f"all its topics: {_describe(topics)}"
    )


def plan_inputs(
    path: str,
    topics: Mapping[str, TopicInfo],
    *,
    cameras: Sequence[str],
    pose_source: str,
    templates: TopicTemplates,
    cameras_given: bool = False,
    tf_topics: Sequence[str] = ("/tf", "/tf_static"),
) -> InputPlan:
    """Match the topic flags against the topics of the bag at ``path``.

    Args:
        path: The bag (for messages).
        topics: The bag's topics (``BagReader.topics``).
        cameras: The configured camera namespaces.
        pose_source: The configured pose source.
        templates: The topic flags.
        cameras_given: The cameras were named on the command line: never replaced by those found in the bag.
        tf_topics: The TF topics (``pose_source: tf`` needs one of them in the bag).

    Raises:
        DataError: no image topic matches; a required stream (camera_info, the pose) is absent; a topic's type
            cannot be used; a literal name with several cameras; pose topics of different types.
    """
    notes: list[str] = []
    cams = list(cameras)
    check_literals(templates, cams)
    if is_template(templates.image) and not cameras_given:
        found = _found_cameras(topics, templates.image)
        if found and not set(cams) <= set(found):
            notes.append(f"cameras {cams} have no image topic in the bag; using {found} found in it")
            cams = found
    names = {c: CameraTopics.for_camera(c, templates) for c in cams}
    present = [c for c in cams if names[c].image in topics]
    if not present:
        raise DataError(_no_image_message(path, topics, (n.image for n in names.values())))
    if len(present) < len(cams):
        notes.append(f"cameras {[c for c in cams if c not in present]} have no image topic in the bag")
    problems: list[str] = []
    pose_types: dict[str, str] = {}
    for c in present:
        for stream in INPUT_ORDER:
            topic = getattr(names[c], stream)
            info = topics.get(topic)
            if stream == "pose" and pose_source == "tf":
                continue  # poses come from TF; a pose topic is not read
            if info is None:
                if stream not in OPTIONAL_STREAMS:
                    problems.append(f"{flag_of(stream)} expected {topic} ({_types_text(stream)}), not in the bag")
                continue
            if info.msgtype not in ACCEPTED_TYPES[stream]:
                problems.append(f"{flag_of(stream)} {topic} is {info.msgtype}; accepted: {_types_text(stream)}")
            elif stream == "pose":
                pose_types[topic] = info.msgtype
    if len(set(pose_types.values())) > 1:
        problems.append(f"--pose-topic: the cameras' pose topics differ in type ({_describe_types(pose_types)})")
    if pose_source == "tf" and not any(t in topics for t in tf_topics):
        problems.append(f"--pose-source tf: neither {' nor '.join(tf_topics)} is in the bag")
    if problems:
        hint = ""
        if pose_source != "tf" and any(t in topics for t in tf_topics) and not pose_types:
            hint = " (poses in TF? --pose-source tf --map-frame FRAME)"
        raise DataError(f"{path}: {'; '.join(problems)}{hint}; the bag has: {_describe(topics)}")
    source = pose_source
    if pose_types:
        (msgtype,) = set(pose_types.values())
        source = POSE_SOURCE_OF_TYPE[msgtype]
        if source != pose_source:
            notes.append(
                f"pose topic {', '.join(sorted(pose_types))} is {msgtype}: pose_source {source} "
                f"(the configuration says {pose_source})"
            )
    return InputPlan(cameras=cams, pose_source=source, topics={c: names[c] for c in cams}, notes=notes)


def _describe_types(types: Mapping[str, str]) -> str:
    return ", ".join(f"{t} {m}" for t, m in sorted(types.items()))
