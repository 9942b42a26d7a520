"""Markdown tables and plots of the quality benchmarks (``bench suite``, ``bench quality``)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["fmt", "markdown_table", "plot_suite"]


def fmt(v: Any, digits: int = 3) -> str:
    """A cell: numbers rounded, None as a dash."""
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(fmt(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def plot_suite(runs: list[dict[str, Any]], out: Path) -> list[Path]:
    """Progress curves, per-class IoU bars, ms/frame and MB against sequence length and building size."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    if not runs:
        return written
    first = runs[0]
    fig, ax = plt.subplots(figsize=(6, 4))
    for m in first["methods"].values():
        ax.plot(
            m.get("progress", []),
            [v if v is not None else float("nan") for v in m.get("progress_iou", [])],
            label=m["name"],
        )
    ax.set(xlabel="share of the sequence", ylabel="IoU vs final-visible target", title=f"progress: {first['key']}")
    ax.legend(fontsize=6)
    fig.tight_layout()
    written.append(out / "progress.png")
    fig.savefig(written[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(11, 4))
    names = list(first["methods"])
    classes = list(next(iter(first["methods"].values()))["per_class"])
    width = 0.8 / max(1, len(names))
    for n, key in enumerate(names):
        pc = first["methods"][key]["per_class"]
        ax.bar(
            [i + n * width for i in range(len(classes))],
            [pc[c] or 0.0 for c in classes],
            width,
            label=first["methods"][key]["name"],
        )
    ax.set_xticks([i + 0.4 for i in range(len(classes))], classes, rotation=45, fontsize=7)
    ax.set(ylabel="IoU", title=f"per-class IoU: {first['key']}")
    ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    written.append(out / "per_class.png")
    fig.savefig(written[-1], dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    longest = max(runs, key=lambda r: r["spec"]["frames"])
    for m in longest["methods"].values():
        axes[0].plot(range(1, len(m["ms_curve"]) + 1), m["ms_curve"], label=m["name"], lw=0.8)
        axes[1].plot(
            [p["frame"] for p in m["memory_curve"]], [p["mb"] for p in m["memory_curve"]], marker="o", label=m["name"]
        )
    axes[0].set(xlabel="frame", ylabel="integrate ms", yscale="log", title=f"cost per frame: {longest['key']}")
    axes[1].set(xlabel="frame", ylabel="MB", title="memory along the sequence")
    axes[1].legend(fontsize=6)
    fig.tight_layout()
    written.append(out / "cost_vs_length.png")
    fig.savefig(written[-1], dpi=110)
    plt.close(fig)

    # The size curve: buildings of one frame count and image size that differ in their number of rooms.
    sized = [r for r in runs if r["spec"]["scene"] == "building" and r["spec"].get("rooms_per_side")]
    buildings = sorted(sized, key=lambda r: r["grid_m3"])
    if buildings:
        fig, axes = plt.subplots(1, 2, figsize=(10, 4))
        keys = list(buildings[0]["methods"])
        for key in keys:
            pts = [(r["grid_m3"], r["methods"][key]) for r in buildings if key in r["methods"]]
            axes[0].plot([p[0] for p in pts], [p[1]["ms_per_frame"] for p in pts], marker="o", label=pts[0][1]["name"])
            axes[1].plot([p[0] for p in pts], [p[1]["memory_mb"] for p in pts], marker="o", label=pts[0][1]["name"])
        title = f"cost vs building size ({buildings[0]['spec']['frames']} frames each)"
        axes[0].set(xlabel="building volume (m³)", ylabel="median integrate ms/frame", title=title)
        axes[1].set(xlabel="building volume (m³)", ylabel="MB at the end", title="memory vs building size")
        axes[1].legend(fontsize=6)
        fig.tight_layout()
        written.append(out / "cost_vs_building.png")
        fig.savefig(written[-1], dpi=110)
        plt.close(fig)
    return written
