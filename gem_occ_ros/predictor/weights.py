"""The weights file: format, version, architecture, tensors and metadata; loading never half-succeeds."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch

from gem_occ_ros.errors import WeightsError
from gem_occ_ros.predictor.network import LocalNet, NetSpec

__all__ = ["DEFAULT_WEIGHTS", "FORMAT", "VERSION", "load_weights", "resolve_weights", "save_weights"]

FORMAT = "gemocc_local"
VERSION = 1
DEFAULT_WEIGHTS = Path(__file__).resolve().parent / "weights" / "gemocc_local_v1.pt"
"""The weights shipped in the package (trained on the simulator; see weights/MODEL_CARD.md)."""


def resolve_weights(path: str | Path | None) -> Path:
    """The file a config value names; empty or None means the shipped weights."""
    return DEFAULT_WEIGHTS if not path else Path(path).expanduser()


def save_weights(path: str | Path, net: LocalNet, *, meta: dict[str, Any]) -> Path:
    """Write ``net`` and ``meta`` (plain JSON-like values) as a weights file; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # Plain JSON types only: anything else (e.g. torch's TorchVersion string) would make the file
    # unreadable by the safe loader (weights_only=True).
    meta = json.loads(json.dumps(meta, default=str))
    blob = {
        "format": FORMAT,
        "version": VERSION,
        "spec": net.spec.to_dict(),
        "state_dict": {k: v.detach().cpu().clone() for k, v in net.state_dict().items()},
        "meta": meta,
    }
    tmp = path.with_name(path.name + ".tmp")
    torch.save(blob, tmp)
    tmp.replace(path)  # atomic: a crash never leaves a truncated weights file under the real name
    return path


def load_weights(path: str | Path) -> tuple[LocalNet, dict[str, Any]]:
    """Rebuild the network of a weights file, in eval mode, with its metadata.

    Raises:
        WeightsError: naming the file, when it is missing, unreadable, of another format or version,
            or its tensors do not fit the architecture it declares.
    """
    path = Path(path)
    if not path.is_file():
        raise WeightsError(f"{path}: predictor weights file not found")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types (pickle, zip, runtime) for a bad file
        raise WeightsError(f"{path}: not a readable predictor weights file ({type(exc).__name__}: {exc})") from exc
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise WeightsError(f"{path}: not a {FORMAT} weights file")
    if blob.get("version") != VERSION:
        raise WeightsError(f"{path}: weights version {blob.get('version')!r}, this gem_occ_ros reads version {VERSION}")
    try:
        spec = NetSpec.from_dict(dict(blob["spec"]))
        net = LocalNet(spec)
        net.load_state_dict(blob["state_dict"], strict=True)
    except (KeyError, TypeError, ValueError, RuntimeError, IndexError) as exc:
        raise WeightsError(f"{path}: weights do not fit the network they declare: {exc}") from exc
    meta = blob.get("meta") or {}
    if not isinstance(meta, dict):
        raise WeightsError(f"{path}: metadata is not a mapping")
    net.eval()
    return net, meta
