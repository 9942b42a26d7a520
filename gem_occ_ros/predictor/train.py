"""Training loop of the local network: deterministic, checkpointed every epoch, resumable."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812 - the torch idiom

from gem_occ_ros.errors import DataError, WeightsError
from gem_occ_ros.predictor.dataset import FrameSet, augment_batch
from gem_occ_ros.predictor.losses import LossWeights, class_weights, local_loss
from gem_occ_ros.predictor.network import LocalNet, NetSpec
from gem_occ_ros.predictor.weights import save_weights

__all__ = ["TrainOptions", "TrainResult", "train"]

CANONICAL_FX_NORM = 1.0
"""The network predicts depth for a camera with fx / W equal to this."""


@dataclass
class TrainOptions:
    """Optimisation settings (all recorded in the weights' metadata)."""

    epochs: int = 20
    batch_size: int = 16
    lr: float = 2e-3
    weight_decay: float = 1e-4
    warmup_steps: int = 100
    seed: int = 0
    augment: bool = True
    spec: NetSpec = field(default_factory=NetSpec)
    loss: LossWeights = field(default_factory=LossWeights)

    def to_dict(self) -> dict[str, Any]:
        d = {k: v for k, v in asdict(self).items() if k not in ("spec", "loss")}
        return {**d, "spec": self.spec.to_dict(), "loss": asdict(self.loss)}


@dataclass
class TrainResult:
    """What a run produced."""

    weights: Path | None
    history: list[dict[str, float]]
    seconds: float
    steps: int


def _lr_lambda(total: int, warmup: int) -> Callable[[int], float]:
    def f(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        t = (step - warmup) / max(1, total - warmup)
        return 0.02 + 0.98 * 0.5 * (1.0 + math.cos(math.pi * min(t, 1.0)))

    return f


def _evaluate_loss(net: LocalNet, frames: FrameSet, cls_w: torch.Tensor, opts: TrainOptions) -> dict[str, float]:
    net.eval()
    sums: dict[str, float] = {}
    n = 0
    with torch.inference_mode():
        for s in range(0, len(frames), opts.batch_size):
            idx = np.arange(s, min(s + opts.batch_size, len(frames)))
            rgb, depth, sem = augment_batch(frames, idx, np.random.default_rng(0), augment=False)
            y = F.interpolate(net(rgb), size=depth.shape[-2:], mode="bilinear", align_corners=False)
            _, logs = local_loss(y, depth, sem, cls_weights=cls_w, weights=opts.loss)
            for k, v in logs.items():
                sums[k] = sums.get(k, 0.0) + v * len(idx)
            n += len(idx)
    net.train()
    return {f"val_{k}": v / max(n, 1) for k, v in sums.items()}


def train(
    frames: FrameSet,
    *,
    out: str | Path,
    opts: TrainOptions | None = None,
    val: FrameSet | None = None,
    checkpoint: str | Path | None = None,
    resume: bool = False,
    progress: bool = True,
    meta: dict[str, Any] | None = None,
    stop_after: int | None = None,
) -> TrainResult:
    """Train the local network on ``frames`` and write the weights file ``out``.

    Args:
        frames: Training frames (all at the network's input resolution).
        out: Weights file to write at the end.
        opts: Optimisation settings.
        val: Optional held-out frames, evaluated after every epoch.
        checkpoint: Checkpoint file, written after every epoch (default: ``out`` + ``.ckpt``).
        resume: Continue from ``checkpoint`` if it exists; the run then ends exactly as an
            uninterrupted one would (all randomness is derived from the seed and the epoch).
        progress: Show a tqdm progress bar.
        meta: Extra metadata for the weights file (command, data seeds ...).
        stop_after: Stop after this epoch with only the checkpoint written (a planned interruption);
            the result's ``weights`` is then None.
    """
    opts = opts or TrainOptions()
    if len(frames) < opts.batch_size:
        raise DataError(f"need at least batch_size={opts.batch_size} training frames, got {len(frames)}")
    out = Path(out)
    ckpt_path = Path(checkpoint) if checkpoint else out.with_name(out.name + ".ckpt")
    torch.manual_seed(opts.seed)
    net = LocalNet(opts.spec)
    net.train()
    cls_w_np = class_weights(frames.class_counts())
    cls_w = torch.from_numpy(cls_w_np)
    steps_per_epoch = len(frames) // opts.batch_size
    total = steps_per_epoch * opts.epochs
    opt = torch.optim.AdamW(net.parameters(), lr=opts.lr, weight_decay=opts.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, _lr_lambda(total, opts.warmup_steps))
    start_epoch, history, seconds = 0, [], 0.0
    if resume and ckpt_path.is_file():
        try:
            ck = torch.load(ckpt_path, map_location="cpu", weights_only=True)
            if ck["options"] != opts.to_dict() or ck["num_frames"] != len(frames):
                raise WeightsError(f"{ckpt_path}: checkpoint was made with other options or data; not resuming")
            net.load_state_dict(ck["net"])
            opt.load_state_dict(ck["opt"])
            sched.load_state_dict(ck["sched"])
        except (KeyError, RuntimeError, ValueError) as exc:
            raise WeightsError(f"{ckpt_path}: cannot resume from this checkpoint: {exc}") from exc
        start_epoch, history, seconds = int(ck["epoch"]), list(ck["history"]), float(ck["seconds"])
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total, initial=start_epoch * steps_per_epoch, desc="train", unit="step", dynamic_ncols=True)
    end = opts.epochs if stop_after is None else min(opts.epochs, stop_after)
    for epoch in range(start_epoch, end):
        t0 = time.perf_counter()
        rng = np.random.default_rng([opts.seed, epoch])
        perm = rng.permutation(len(frames))
        sums: dict[str, float] = {}
        for s in range(steps_per_epoch):
            idx = perm[s * opts.batch_size : (s + 1) * opts.batch_size]
            rgb, depth, sem = augment_batch(frames, idx, rng, augment=opts.augment)
            y = F.interpolate(net(rgb), size=depth.shape[-2:], mode="bilinear", align_corners=False)
            loss, logs = local_loss(y, depth, sem, cls_weights=cls_w, weights=opts.loss)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 5.0)
            opt.step()
            sched.step()
            for k, v in logs.items():
                sums[k] = sums.get(k, 0.0) + v
            if bar is not None:
                bar.update(1)
                bar.set_postfix(epoch=epoch + 1, loss=f"{logs['loss']:.3f}")
        record = {"epoch": epoch + 1, **{k: v / steps_per_epoch for k, v in sums.items()}}
        if val is not None and len(val):
            record.update(_evaluate_loss(net, val, cls_w, opts))
        seconds += time.perf_counter() - t0
        record["seconds"] = seconds
        history.append(record)
        ckpt_path.parent.mkdir(parents=True, exist_ok=True)
        tmp = ckpt_path.with_name(ckpt_path.name + ".tmp")
        torch.save(
            {
                "epoch": epoch + 1,
                "net": net.state_dict(),
                "opt": opt.state_dict(),
                "sched": sched.state_dict(),
                "history": history,
                "seconds": seconds,
                "options": opts.to_dict(),
                "num_frames": len(frames),
            },
            tmp,
        )
        tmp.replace(ckpt_path)
        if bar is not None:
            bar.write(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in record.items()))
    if bar is not None:
        bar.close()
    if end < opts.epochs:
        return TrainResult(weights=None, history=history, seconds=seconds, steps=end * steps_per_epoch)
    net.eval()
    w, h = frames.size
    full_meta = {
        "input_size": [w, h],
        "fx_norm_canonical": CANONICAL_FX_NORM,
        "class_weights": [float(x) for x in cls_w_np],
        "train_options": opts.to_dict(),
        "train_frames": len(frames),
        "train_seconds": seconds,
        "train_steps": total,
        "history": history,
        **(meta or {}),
    }
    save_weights(out, net, meta=full_meta)
    return TrainResult(weights=out, history=history, seconds=seconds, steps=total)
