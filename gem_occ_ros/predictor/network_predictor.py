"""``rgbd`` and ``rgb`` modes: the trained network on the CPU."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812 - the torch idiom

from gem_occ_ros.errors import ConfigError, InputError, WeightsError
from gem_occ_ros.predictor.base import LocalPredictor, labels_to_evidence
from gem_occ_ros.predictor.config import PredictorConfig
from gem_occ_ros.predictor.depth import clean_depth
from gem_occ_ros.predictor.network import CH_CONF_GEO, CH_CONF_SEM, CH_LOGB, CH_LOGD, CH_SEM, LocalNet
from gem_occ_ros.predictor.weights import load_weights, resolve_weights
from gem_occ_ros.types import LocalEvidence, Observation

__all__ = ["NetworkOutput", "NetworkPredictor", "run_network"]


@dataclass
class NetworkOutput:
    """Everything the network says about one frame, on the frame's pixel grid.

    Attributes:
        depth: (H, W) float32 metric depth (m); empty (0, 0) when not asked for (also sigma, conf_geo).
        depth_sigma: (H, W) float32 depth std-dev (m).
        sem_prob: (H, W, 11) float32 class distribution.
        conf_sem: (H, W) float32 probability that the argmax class is right.
        conf_geo: (H, W) float32 probability that the depth is within a factor 1.25.
    """

    depth: np.ndarray
    depth_sigma: np.ndarray
    sem_prob: np.ndarray
    conf_sem: np.ndarray
    conf_geo: np.ndarray


def run_network(
    net: LocalNet,
    rgb: np.ndarray,
    fx: float,
    *,
    net_size: tuple[int, int],
    channels_last: bool = False,
    need_depth: bool = True,
) -> NetworkOutput:
    """Run the network on one (H, W, 3) uint8 image and bring its outputs back to (H, W).

    Args:
        net: The network, in eval mode.
        rgb: The image.
        fx: Focal length (px) of ``rgb``; the canonical depth is rescaled by ``fx / W``.
        net_size: (width, height) the network runs at.
        channels_last: Feed the network channels-last tensors.
        need_depth: Upsample the depth channels too (rgbd mode does not need them: they stay empty).
    """
    h, w = rgb.shape[:2]
    nw, nh = net_size
    with torch.inference_mode():
        # torch shares numpy's memory and warns on a read-only array (a decoded CompressedImage is one): copy those.
        src = np.ascontiguousarray(rgb) if rgb.flags.writeable else np.array(rgb)
        x = torch.from_numpy(src).permute(2, 0, 1).unsqueeze(0).float()
        if (h, w) != (nh, nw):
            x = F.interpolate(x, size=(nh, nw), mode="bilinear", align_corners=False, antialias=True)
        if channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        y = net(x)
        # Softmax at the network's 1/4 grid, then upsample the probabilities: bilinear weights are a
        # convex combination, so they stay distributions, and 11 exps per pixel at full size are saved.
        # Channels-last makes the upsampled tensor already (H, W, 11) in memory.
        prob = torch.softmax(y[:, CH_SEM], dim=1).contiguous(memory_format=torch.channels_last)
        prob = F.interpolate(prob, size=(h, w), mode="bilinear", align_corners=False)[0].permute(1, 2, 0)
        chans = [CH_CONF_SEM, CH_CONF_GEO, CH_LOGD, CH_LOGB] if need_depth else [CH_CONF_SEM]
        rest = F.interpolate(y[:, chans], size=(h, w), mode="bilinear", align_corners=False)[0]
        conf_sem = torch.sigmoid(rest[0]).numpy()
        if need_depth:
            scale = float(fx) / float(w)  # the canonical camera has fx / W == 1
            depth_t = torch.exp(rest[2]) * scale
            sigma = (depth_t * (math.sqrt(2.0) * torch.exp(rest[3].clamp(-8.0, 4.0)))).numpy()
            conf_geo = torch.sigmoid(rest[1]).numpy()
            depth = depth_t.numpy()
        else:
            depth = sigma = conf_geo = np.zeros((0, 0), np.float32)
    return NetworkOutput(
        depth=depth,
        depth_sigma=sigma,
        sem_prob=np.ascontiguousarray(prob.numpy()),
        conf_sem=conf_sem,
        conf_geo=conf_geo,
    )


class NetworkPredictor(LocalPredictor):
    """The network modes.

    ``rgbd``: the sensor depth, cleaned of invalid, out-of-range, edge and flying pixels, with
    ``depth_sigma`` None (the core's sensor noise model); semantics and eta = P(class right) from
    the network. A frame without depth falls back to the network's depth, as in ``rgb``.

    ``rgb``: depth, its std-dev, semantics from the network, eta = P(class right) * P(depth right);
    any sensor depth is ignored (monocular, as in the paper's local setting).

    A given semantic image replaces the network's semantics in both modes (and with sensor depth,
    the network is not run at all). Outputs are upsampled to the observation's grid; K is unchanged.
    """

    def __init__(self, cfg: PredictorConfig) -> None:
        if cfg.mode not in ("rgbd", "rgb"):
            raise ConfigError(f"predictor.mode: {cfg.mode!r} is not a network mode (rgbd, rgb)")
        self.cfg = cfg
        self.mode = cfg.mode
        self.weights_path = resolve_weights(cfg.weights)
        net, meta = load_weights(self.weights_path)
        try:
            tw, th = (int(v) for v in meta["input_size"])
        except (KeyError, TypeError, ValueError) as exc:
            raise WeightsError(f"{self.weights_path}: metadata lacks input_size [width, height]") from exc
        self.net_size = (cfg.net_width, cfg.net_height) if cfg.net_width else (tw, th)
        self.meta = meta
        # Process-wide: torch has one intra-op pool; the node runs one predictor.
        torch.set_num_threads(cfg.num_threads)
        if cfg.channels_last:
            net = net.to(memory_format=torch.channels_last)  # type: ignore[call-overload]  # Module.to takes memory_format (**kwargs); the stubs omit it
        self.net = net

    def infer(self, obs: Observation, *, need_depth: bool = True) -> NetworkOutput:
        """The raw network outputs for one observation (for evaluation and tests)."""
        return run_network(
            self.net,
            obs.rgb,
            float(obs.K[0, 0]),
            net_size=self.net_size,
            channels_last=self.cfg.channels_last,
            need_depth=need_depth,
        )

    def predict(self, obs: Observation) -> LocalEvidence:
        """Evidence for one observation in this predictor's mode."""
        cfg = self.cfg
        h, w = obs.shape
        if obs.rgb.shape != (h, w, 3) or obs.rgb.dtype != np.uint8:
            raise InputError(f"rgb: expected (H, W, 3) uint8, got {obs.rgb.shape} {obs.rgb.dtype}")
        sensor_depth = obs.depth if self.mode == "rgbd" else None
        sensor = sensor_depth is not None
        labelled = obs.semantic is not None
        out = None if (sensor and labelled) else self.infer(obs, need_depth=not sensor)
        if sensor_depth is not None:
            depth, valid = clean_depth(
                sensor_depth,
                min_depth=cfg.min_depth,
                max_depth=cfg.max_depth,
                edge_threshold=cfg.edge_threshold,
                min_support=cfg.min_support,
            )
            sigma = None
            geo_conf = None
        else:
            assert out is not None
            depth, sigma = out.depth, out.depth_sigma
            valid = (depth >= cfg.min_depth) & (depth <= cfg.max_depth) & (sigma <= cfg.max_rel_sigma * depth)
            depth = np.where(valid, depth, np.float32(0.0)).astype(np.float32, copy=False)
            geo_conf = out.conf_geo
        if labelled:
            prob, conf = labels_to_evidence(
                obs.semantic,
                (h, w),
                label_confidence=cfg.label_confidence,
                labelled_confidence=cfg.labelled_confidence,
                unlabelled_confidence=cfg.unlabelled_confidence,
            )
        else:
            assert out is not None
            prob, conf = out.sem_prob, out.conf_sem
        if geo_conf is not None:
            conf = conf * geo_conf
        if cfg.min_confidence > 0:
            valid = valid & (conf >= cfg.min_confidence)
        return LocalEvidence(
            depth=depth,
            sem_prob=prob,
            confidence=conf.astype(np.float32, copy=False),
            valid=valid,
            K=np.asarray(obs.K, dtype=np.float64).copy(),
            T_world_cam=np.asarray(obs.T_world_cam, dtype=np.float64).copy(),
            stamp=float(obs.stamp),
            depth_sigma=sigma,
        )
