"""Top-down picture of a simulated sequence: semantic floor plan per storey, room ids, doorways, camera path."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gem_occ_ros.data.sequence import HIOccSequence
from gem_occ_ros.errors import DataError
from gem_occ_ros.labels import CLASS_NAMES, NUM_CLASSES, label_colors

__all__ = ["overview_picture", "top_down_labels"]


def top_down_labels(labels: np.ndarray, k0: int, k1: int) -> np.ndarray:
    """(nx, ny) label of the highest occupied non-ceiling voxel in z slices [k0, k1); 0 free, 255 outside."""
    sl = labels[:, :, k0:k1]
    occ = (sl >= 2) & (sl <= NUM_CLASSES)
    has = occ.any(axis=2)
    top = sl.shape[2] - 1 - np.argmax(occ[:, :, ::-1], axis=2)
    out = np.where(has, np.take_along_axis(sl, top[..., None], axis=2)[..., 0], 0).astype(np.uint8)
    inside = (sl != 255).any(axis=2)
    out[~inside & ~has] = 255
    return out


def overview_picture(sequence: str | Path, out_png: str | Path, *, dpi: int = 110) -> Path:
    """Write a PNG of the sequence's scene seen from above, one panel per storey.

    Each panel shows the highest non-ceiling surface below 2 m above that storey's floor in class colours,
    room ids at room centres, doorways as black bars, and the part of the camera path on that storey.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    seq = HIOccSequence.open(sequence)
    if not seq.has_scene_gt():
        raise DataError(f"{sequence}: no scene ground truth to draw")
    gt = seq.scene_gt()
    g = gt.grid
    rooms = seq.rooms
    floors = sorted({round(r["lo"][2], 3) for r in rooms if r["kind"] != "stairwell"}) or [float(g.origin[2] + 0.3)]
    poses = seq.poses()
    cam = poses[:, :3, 3]
    fig, axes = plt.subplots(1, len(floors), figsize=(7.5 * len(floors), 6.5), squeeze=False)
    ext = [g.origin[0], g.origin[0] + g.extent[0], g.origin[1], g.origin[1] + g.extent[1]]
    for ax, zf in zip(axes[0], floors):
        k0 = max(0, int((zf - g.origin[2]) / g.voxel_size) - 1)
        k1 = min(g.shape[2], int((zf + 2.0 - g.origin[2]) / g.voxel_size))
        td = top_down_labels(gt.labels, k0, k1)
        img = label_colors(td).astype(np.float32) / 255
        img[td == 0] = 0.93
        img[td == 255] = 1.0
        ax.imshow(np.transpose(img, (1, 0, 2)), origin="lower", extent=ext, interpolation="nearest")
        for r in rooms:
            if abs(r["lo"][2] - zf) > 0.5 and not (r["kind"] == "stairwell" and r["lo"][2] <= zf < r["hi"][2]):
                continue
            cx, cy = (r["lo"][0] + r["hi"][0]) / 2, (r["lo"][1] + r["hi"][1]) / 2
            ax.text(
                cx,
                cy,
                str(r["id"]),
                ha="center",
                va="center",
                fontsize=13,
                weight="bold",
                bbox={"boxstyle": "circle", "fc": "white", "ec": "black", "alpha": 0.85},
            )
        for d in seq.doorways:
            if abs(d["center"][2] - zf) > 0.5:
                continue
            x, y = d["center"][0], d["center"][1]
            hw = d["width"] / 2
            if d["normal_axis"] == 0:
                ax.plot([x, x], [y - hw, y + hw], color="black", lw=3)
            else:
                ax.plot([x - hw, x + hw], [y, y], color="black", lw=3)
        on = (cam[:, 2] > zf + 0.5) & (cam[:, 2] < zf + 2.5)
        if on.any():
            p = np.where(on[:, None], cam, np.nan)
            style = "o-" if seq.kind == "panoramic" else "-"
            ax.plot(p[:, 0], p[:, 1], style, color="black", lw=1.2, ms=3)
            first = np.flatnonzero(on)[0]
            ax.plot(cam[first, 0], cam[first, 1], "o", color="lime", ms=9, mec="black")
        ax.set_title(f"{seq.scene_id}: storey at z = {zf:.2f} m")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_aspect("equal")
    handles = [Patch(color=label_colors(np.array([c]))[0] / 255, label=CLASS_NAMES[c - 1]) for c in range(2, 12)]
    fig.legend(handles=handles, loc="lower center", ncol=10, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    out = Path(out_png)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out
