"""Configuration of the local predictor (section ``predictor``)."""

from __future__ import annotations

from dataclasses import dataclass

from gem_occ_ros.config_section import ConfigSection, param
from gem_occ_ros.errors import ConfigError
from gem_occ_ros.labels import NUM_CLASSES

__all__ = ["PredictorConfig"]


@dataclass
class PredictorConfig(ConfigSection):
    """Local predictor: mode, weights, threads, label handling and depth cleaning."""

    mode: str = param(
        "oracle",
        "rgbd: sensor depth + network semantics; rgb: all from the network; "
        "oracle: depth and labels from the observation (no network)",
        choices=("rgbd", "rgb", "oracle"),
    )
    weights: str = param("", "Network weights file; empty = the weights shipped in the package")
    num_threads: int = param(2, "torch intra-op threads", min=1, max=64)
    net_width: int = param(0, "Network input width (px); 0 = the width the weights were trained at", min=0, max=2048)
    net_height: int = param(0, "Network input height (px); 0 = the height the weights were trained at", min=0, max=2048)
    channels_last: bool = param(False, "Run the network in channels-last memory format (measure before enabling)")
    label_confidence: float = param(
        0.9, "Probability mass put on a given label when labels come from the observation", min=0.1, max=1.0
    )
    labelled_confidence: float = param(
        1.0, "Evidence confidence eta of pixels with a given label 1..11", min=0.0, max=1.0
    )
    unlabelled_confidence: float = param(
        0.3, "Evidence confidence eta of pixels without a usable label (0, 255, or no semantic image)", min=0.0, max=1.0
    )
    min_depth: float = param(0.1, "Depth below this (m) is invalid (rgbd and rgb modes)", min=0.0, max=10.0)
    max_depth: float = param(10.0, "Depth above this (m) is invalid (rgbd and rgb modes)", min=0.1, max=100.0)
    edge_threshold: float = param(
        0.08,
        "rgbd: a pixel whose 8-neighbour depth differs by more than this fraction of its depth lies on an edge and is "
        "dropped; 0 disables the edge filter",
        min=0.0,
        max=10.0,
    )
    min_support: int = param(
        3, "rgbd: a pixel needs this many consistent valid 8-neighbours (else it is a flying pixel)", min=0, max=8
    )
    max_rel_sigma: float = param(
        0.5, "rgb: predicted depth with sigma/depth above this is invalid", min=0.01, max=100.0
    )
    min_confidence: float = param(0.0, "Pixels whose confidence eta is below this carry no evidence", min=0.0, max=1.0)

    @property
    def needs_depth(self) -> bool:
        """Whether the mode takes its depth from the observation only (oracle): a frame without a depth image
        cannot be integrated, so the synchronizer waits for depth as for a required stream."""
        return self.mode == "oracle"

    def validate(self, *, prefix: str = "") -> None:
        if self.label_confidence * NUM_CLASSES < 1.0:
            raise ConfigError(
                f"{prefix}label_confidence: {self.label_confidence} would not make the given label the most likely"
                f" (needs >= 1/{NUM_CLASSES})"
            )
        if self.min_depth >= self.max_depth:
            raise ConfigError(f"{prefix}min_depth: {self.min_depth} must be below max_depth {self.max_depth}")
        if (self.net_width == 0) != (self.net_height == 0):
            raise ConfigError(f"{prefix}net_width: set both net_width and net_height, or neither")
        if 0 < self.net_width < 32 or 0 < self.net_height < 32:
            raise ConfigError(f"{prefix}net_width: network input must be at least 32x32")
