"""What the demo tests share: a parameters file with reliable inputs, and a look at the demo's picture."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from gem_occ_ros.labels import CLASS_COLORS, CLASS_IDS

CONFIG = Path(__file__).resolve().parents[1] / "config" / "gem_occ.yaml"


def reliable_config(path: Path, *, pose_speed_check: bool = True) -> Path:
    """config/gem_occ.yaml with reliable camera inputs: the bag is offered reliably, so no frame is lost in
    transport and the counts the tests check are the node's, not the network's.

    ``pose_speed_check=False`` turns ``node.max_pose_speed`` off: a demo of a few frames spreads the simulator's
    whole camera path over them, so the camera jumps metres between frames 0.1 s apart (over 20 m/s), which the
    node rightly rejects as pose jumps.
    """
    text = CONFIG.read_text()
    edits = [("input_reliability: best_effort", "input_reliability: reliable")]
    if not pose_speed_check:
        edits.append(("max_pose_speed: 10.0", "max_pose_speed: 0.0"))
    for old, new in edits:
        assert text.count(old) == 1, f"{CONFIG} has no single '{old}'"
        text = text.replace(old, new)
    path.write_text(text)
    return path


def classes_drawn(png: Path, *, min_pixels: int = 500) -> set[int]:
    """Class ids whose colour covers at least ``min_pixels`` of the picture's map panels (left of the legend)."""
    rgb = np.asarray(Image.open(png).convert("RGB"))
    panels = rgb[:, : int(0.8 * rgb.shape[1])]
    return {c for c in CLASS_IDS if (panels == CLASS_COLORS[c]).all(axis=-1).sum() >= min_pixels}
