"""Write ``MODEL_CARD.md`` for a weights file from its metadata, an evaluation and a benchmark.

Usage: ``python -m gem_occ_ros.predictor.model_card WEIGHTS --heldout DIR [--bench BENCH.json] --out CARD.md``
(evaluates, records the figures in the weights' metadata, writes the card); without ``--heldout`` only
renders the card from ``--eval EVAL.json`` or from the evaluation recorded in the weights.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

__all__ = ["render_card"]


def _fmt(v: object) -> str:
    return f"{v:.3f}" if isinstance(v, float) else str(v)


def render_card(
    weights: Path, meta: dict, params: int, evaluation: dict, bench: dict | None, *, notes: list[str] | None = None
) -> str:
    """The model card as Markdown."""
    opts = meta.get("train_options", {})
    w, h = meta.get("input_size", ["?", "?"])
    hist = meta.get("history") or [{}]
    lines = [
        f"# Model card: `{weights.name}`",
        "",
        "Local predictor of GEM-Occ (paper: local encoder E_theta): one RGB image -> metric depth with a",
        "Laplace uncertainty, semantic logits over the 11 HIOcc classes, and two confidences (argmax class",
        "right; depth within a factor 1.25). Trained in this repository from scratch; no pretrained weights.",
        "",
        "## Network",
        f"- Depthwise-separable U-Net, {params / 1e6:.2f} M parameters, file {weights.stat().st_size / 1e6:.1f} MB",
        f"- Architecture (NetSpec): `{json.dumps(opts.get('spec', {}))}`",
        f"- Input {w}x{h} RGB (any image is resized to it; outputs are upsampled back), outputs at 1/4",
        "- Depth is predicted for a canonical camera with fx / W = 1 and rescaled by the real fx / W",
        "",
        "## Training",
        f"- Command: `{meta.get('command', '?')}`",
        f"- Data: {meta.get('data_description', ', '.join(meta.get('data', [])))}",
        "- Data generation: `python -m gem_occ_ros.predictor.simdata train --out out/predictor/train`"
        " (seeds in `gem_occ_ros/predictor/simdata.py`; the same `gem_occ_ros.data.sim.simulate` as `gem-occ sim`,"
        " no per-frame targets); training images are resized to the network input (RGB bilinear, depth and"
        " labels nearest)",
        f"- Frames: {meta.get('train_frames', '?')}; epochs {opts.get('epochs')}, batch {opts.get('batch_size')},"
        f" lr {opts.get('lr')}, seed {opts.get('seed')}, augmentation {opts.get('augment')}",
        f"- Steps: {meta.get('train_steps', '?')}; training time {meta.get('train_seconds', 0) / 60:.1f} min"
        f" on {meta.get('threads', '?')} thread(s) of a shared 2-core machine ({meta.get('machine', '?')})"
        + (f"; wall time including data generation {meta['wall_minutes']:.0f} min" if "wall_minutes" in meta else ""),
        f"- torch {meta.get('torch', '?')}, created {meta.get('created', '?')}",
        "- Losses: Laplace NLL of log-depth + squared per-image mean log residual (scale), class-balanced",
        "  cross-entropy on labelled pixels, BCE of both confidence heads against correctness",
        *[f"- Note: {n}" for n in (notes or meta.get("notes", []))],
        "- Last epoch: " + ", ".join(f"{k} {_fmt(v)}" for k, v in hist[-1].items()),
        "",
        "## Held-out evaluation",
        f"Seeds never used in training: {meta.get('heldout_description', json.dumps(meta.get('heldout', [])))}.",
        "Images at the simulator's resolution; depth metrics over all pixels with ground-truth depth",
        "(network depth, monocular, no validity filter); mIoU over classes present in the ground truth.",
        "",
        "| metric | value |",
        "|---|---|",
        f"| frames | {evaluation.get('frames')} |",
        f"| depth AbsRel (rgb mode) | {_fmt(evaluation.get('abs_rel'))} |",
        f"| depth delta<1.25 | {_fmt(evaluation.get('delta1'))} |",
        f"| semantic pixel mIoU | {_fmt(evaluation.get('miou'))} |",
        f"| pixel accuracy | {_fmt(evaluation.get('pixel_acc'))} |",
        f"| ECE, semantic confidence (15 bins) | {_fmt(evaluation.get('ece_sem'))} |",
        f"| ECE, depth confidence (15 bins) | {_fmt(evaluation.get('ece_geo'))} |",
        "",
        "Per-class IoU: " + ", ".join(f"{k} {v:.2f}" for k, v in evaluation.get("iou", {}).items()),
        "",
        "Reproduce: `gem-occ eval predictor` (re-simulates the held-out seeds above).",
    ]
    if bench:
        lines += [
            "",
            "## Speed (`gem-occ bench predictor`, ms per frame, this machine, shared with other jobs)",
            "",
            "| mode | size | threads | median | p95 |",
            "|---|---|---|---|---|",
        ]
        for r in bench.get("rows", []):
            size = f"{r['width']}x{r['height']}"
            lines.append(f"| {r['mode']} | {size} | {r['threads']} | {r['median_ms']:.1f} | {r['p95_ms']:.1f} |")
    lines += [
        "",
        "## Limits",
        "- Trained on simulated scenes only (procedural box rooms, synthetic textures and lighting). It does",
        "  not transfer to real images: on real cameras use `rgbd` with an external segmenter publishing",
        "  `<cam>/semantic`, or `oracle`, until retrained on real HIOcc / Occ-ScanNet data with `gem-occ train`.",
        "- Monocular depth (`rgb` mode) is metric only for indoor scenes of the simulator's scale.",
        "- Confidence is calibrated on held-out simulator frames; on other data it is only a ranking.",
        "",
    ]
    return "\n".join(lines)


def finalize(weights: Path, heldout: Path, *, card: Path, bench: dict | None = None, extra: dict | None = None) -> dict:
    """Evaluate ``weights`` on the held-out sequences and the two test frames, record both in its metadata,
    and write the model card. Returns the held-out summary."""
    from gem_occ_ros.predictor.config import PredictorConfig
    from gem_occ_ros.predictor.dataset import iter_observations
    from gem_occ_ros.predictor.evaluate import evaluate
    from gem_occ_ros.predictor.network_predictor import NetworkPredictor
    from gem_occ_ros.predictor.simdata import HELDOUT, TRAIN, describe, test_frames
    from gem_occ_ros.predictor.weights import load_weights, save_weights

    pred = NetworkPredictor(PredictorConfig(mode="rgb", weights=str(weights), num_threads=1))
    summary = evaluate(pred, iter_observations([heldout]))
    per_frame = []
    for obs in test_frames():
        s = evaluate(pred, [obs])
        per_frame.append({k: s[k] for k in ("abs_rel", "delta1", "pixel_acc", "miou")})
    net, meta = load_weights(weights)
    meta.update(
        heldout=HELDOUT,
        heldout_description=describe(HELDOUT),
        heldout_summary=summary,
        test_frames=per_frame,
        data_description=describe(TRAIN),
        **(extra or {}),
    )
    save_weights(weights, net, meta=meta)
    card.write_text(render_card(weights, meta, net.num_parameters(), summary, bench))
    return summary


def main(argv: list[str] | None = None) -> int:
    from gem_occ_ros.predictor.weights import load_weights

    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("weights")
    p.add_argument(
        "--heldout", default=None, help="held-out sequences: evaluate, record in the weights, write the card"
    )
    p.add_argument("--eval", default=None, help="or: JSON of gem-occ eval predictor (default: the recorded one)")
    p.add_argument("--bench", default=None, help="JSON written by gem-occ bench predictor --json")
    p.add_argument("--wall-minutes", type=float, default=None, help="wall time of data generation + training")
    p.add_argument("--note", action="append", default=[], help="a line for the training section (repeatable)")
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    path = Path(a.weights)
    bench = json.loads(Path(a.bench).read_text()) if a.bench else None
    if a.heldout:
        extra = {"notes": a.note, **({"wall_minutes": a.wall_minutes} if a.wall_minutes else {})}
        summary = finalize(path, Path(a.heldout), card=Path(a.out), bench=bench, extra=extra)
        print(json.dumps(summary, indent=2))
        return 0
    net, meta = load_weights(path)
    if a.eval:
        evaluation = json.loads(Path(a.eval).read_text())
    elif "heldout_summary" in meta:
        evaluation = meta["heldout_summary"]
    else:
        p.error("give --heldout DIR or --eval JSON (the weights record no held-out evaluation)")
    notes = a.note or meta.get("notes", [])
    Path(a.out).write_text(render_card(path, meta, net.num_parameters(), evaluation, bench, notes=notes))
    return 0


if __name__ == "__main__":
    sys.exit(main())
