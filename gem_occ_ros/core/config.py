"""Configuration of the memory core (section ``mapper``).

Every threshold of GEM-Occ Appendix B has a field here; names follow the paper (``tau_m``, ``decay`` = λ,
``dl_occ`` = Δℓ_occ, ``dl_free`` = Δℓ_free, ``tau_sem``, ``tau_occ``). Defaults of the log-odds terms are
those of OctoMap (hit 0.7, miss 0.4, clamps 0.12 / 0.97) so the two are comparable.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from gem_occ_ros.config_section import ConfigSection, param
from gem_occ_ros.errors import ConfigError

__all__ = ["CoreConfig"]


@dataclass
class CoreConfig(ConfigSection):
    """GEM-Occ memory core parameters (paper Appendix B)."""

    RETIRED: ClassVar[dict[str, str]] = {
        "free_ray_stride": "free space is carved by projecting the view's cells into the depth image, not by rays "
        "from sampled pixels: docs/free-space.md",
    }

    # --- evidence (B.1)
    max_range: float = param(5.0, "Depth beyond this (m) is invalid", min=0.1, max=100.0)
    min_range: float = param(0.05, "Depth below this (m) is invalid", min=0.0, max=10.0)
    pixel_stride: int = param(1, "Use every n-th pixel in u and v for occupied evidence", min=1, max=16)
    footprint_scale: float = param(
        1.0, "sigma_perp = footprint_scale * pixel footprint (depth * stride / f)", min=0.05, max=10.0
    )
    noise_model: str = param(
        "quadratic",
        "Depth noise sigma_par(z): constant = a; linear = a + b z; quadratic = a + b z^2 (structured light / stereo)",
        choices=("constant", "linear", "quadratic"),
    )
    noise_a: float = param(0.002, "Constant term a (m) of the depth noise model", min=0.0, max=1.0)
    noise_b: float = param(0.002, "Coefficient b of the depth noise model (1 or 1/m)", min=0.0, max=1.0)
    use_predicted_sigma: bool = param(True, "Use LocalEvidence.depth_sigma as sigma_par when the predictor gives one")
    min_sigma: float = param(
        0.015,
        "Lower bound (m) of sigma_perp, the evidence axes across the viewing ray: a surface seen once stays covered "
        "between neighbouring Gaussians",
        min=0.001,
        max=0.5,
    )
    min_sigma_par: float = param(
        0.009,
        "Lower bound (m) of sigma_par, the evidence's thin axis (along the surface normal or the ray, thin_axis): "
        "the thickness of the occupied band in front of a surface",
        min=0.001,
        max=0.5,
    )
    thin_axis: str = param(
        "normal",
        "Axis of the evidence's sigma_par: along the viewing ray (paper Eq. 3) or along the surface normal estimated "
        "from the depth image (where sigma_par < sigma_perp and a normal is found; the ray elsewhere)",
        choices=("ray", "normal"),
    )
    normal_px: int = param(3, "Pixel offset of the neighbours the surface normal is estimated from", min=1, max=32)
    max_sigma: float = param(
        0.033, "Upper bound (m) of a Gaussian's rms axis; fused covariances are scaled back to it", min=0.002, max=1.0
    )
    # --- matching and fusion (B.2)
    tau_m: float = param(9.0, "Mahalanobis gate: evidence fuses when d_M (squared) < tau_m", min=0.01, max=1000.0)
    match_radius: float = param(0.03, "Spatial search radius (m) for match candidates", min=0.001, max=1.0)
    decay: float = param(0.98, "Temporal decay lambda of the accumulated weight w", min=0.0, max=1.0)
    dl_occ: float = param(
        0.85, "Occupied log-odds increment Delta l_occ (per observation, times eta)", min=0.0, max=10.0
    )
    dl_free: float = param(0.4, "Free-space log-odds decrement Delta l_free (per observation, times beta)", min=0.0)
    logodds_min: float = param(-2.0, "Lower clamp of the log-odds l", min=-20.0, max=0.0)
    logodds_max: float = param(3.5, "Upper clamp of the log-odds l", min=0.0, max=20.0)
    insert_voxel: float = param(
        0.03, "Unmatched evidence of one frame within one voxel of this size (m) is inserted as one Gaussian", min=0.001
    )
    hash_cell: float = param(0.1, "Cell size (m) of the spatial hash of memory Gaussians", min=0.01, max=10.0)
    # --- free space (B.2, visibility)
    free_margin: float = param(
        3.0,
        "A Gaussian's overlap with the free segment ends at D - free_margin*max(sigma_meas, sigma_ray), sigma_ray "
        "its own std-dev along the viewing ray: a Gaussian at the hit gets no free evidence whatever its shape",
        min=0.0,
    )
    free_carve_margin: float = param(
        2.0,
        "A free-cache sub-cell is free when its centre's depth < D - free_carve_margin*sigma, sigma the "
        "measurement's own depth noise (predicted or the noise model; not raised to min_sigma_par)",
        min=0.0,
    )
    free_min_beta: float = param(0.05, "Overlap beta below this gives no free-space update", min=0.0, max=1.0)
    free_window: int = param(3, "Max half-width (px) of the min-depth window a Gaussian's footprint covers", min=0)
    free_voxel: float = param(
        0.1, "Voxel size (m) of the sparse free-space cache (each voxel holds 4x4x4 sub-cells)", min=0.01, max=2.0
    )
    free_min_count: int = param(1, "A query is FREE only where this many views marked the cache voxel", min=1)
    # --- maintenance (B.3)
    maintenance_period: int = param(5, "Run merge / prune every n integrated observations; 0 = never", min=0)
    maintenance_budget: int = param(20000, "Gaussians visited per maintenance call (bounds its time)", min=1)
    merge_radius: float = param(0.03, "Merge candidates have centres closer than this (m)", min=0.0, max=1.0)
    merge_mahalanobis: float = param(
        4.0, "Merge candidates overlap: d^T (Sigma_a + Sigma_b)^-1 d below this", min=0.0, max=1000.0
    )
    tau_sem: float = param(0.5, "Merge only when the symmetric KL of the class distributions is below this", min=0.0)
    prune_logodds: float = param(-1.0, "Prune a Gaussian whose log-odds fell below this", min=-20.0, max=20.0)
    prune_free_count: int = param(
        5, "Prune a Gaussian with negative log-odds contradicted by free space this many times", min=1
    )
    prune_entropy: float = param(
        0.95,
        "Prune when the normalized entropy H(p)/ln(C) of the class distribution of labelled evidence exceeds this "
        "after prune_min_obs labelled observations; geometry without labels is never pruned by it; 1.0 = off",
        min=0.0,
        max=1.0,
    )
    prune_min_obs: int = param(
        3, "Labelled observations (count times labelled share) a Gaussian needs before the entropy rule", min=1
    )
    # --- query (B.2)
    # 0.45, not 0.5: with an occupied band about a centimetre thick, 0.5 misses the 5 cm cells whose face a
    # surface lies on (measured against 0.5 in docs/paper-fidelity.md).
    tau_occ: float = param(0.45, "OCCUPIED when P_occ > tau_occ", min=0.0, max=1.0)
    box_sample_resolution: float = param(
        0.05,
        "Box queries coarser than this are evaluated on sub-cells of at most this size; a cell is OCCUPIED if any "
        "sub-cell is (thin surfaces survive coarse grids), FREE if most sub-cells are free",
        min=0.005,
        max=1.0,
    )
    query_cutoff: float = param(3.0, "Gaussians contribute within this Mahalanobis radius (sigmas)", min=1.0, max=6.0)
    # 2 on the 2-core target: with OpenMP's passive wait (set in gem_occ_ros/__init__.py) 2 threads beat 1 when
    # the machine is quiet (29-31 vs 38 ms/frame, load 1.6) and tie with it at load 4-5 (42-72 vs 56-63 ms).
    num_threads: int = param(
        2,
        "numba threads for the core kernels (OpenMP layer, passive wait: idle workers sleep instead of spinning)",
        min=1,
        max=64,
    )

    def validate(self, *, prefix: str = "") -> None:
        if self.logodds_min >= self.logodds_max:
            raise ConfigError(f"{prefix}logodds_min: {self.logodds_min} must be below logodds_max {self.logodds_max}")
        if self.min_range >= self.max_range:
            raise ConfigError(f"{prefix}min_range: {self.min_range} must be below max_range {self.max_range}")
        for key in ("min_sigma", "min_sigma_par"):
            if getattr(self, key) > self.max_sigma:
                raise ConfigError(f"{prefix}{key}: {getattr(self, key)} must not exceed max_sigma {self.max_sigma}")
        # The hash lookups visit the 27 cells around a point: every contributing Gaussian must be within one cell.
        if self.query_cutoff * self.max_sigma > self.hash_cell + 1e-9:
            raise ConfigError(
                f"{prefix}hash_cell: {self.hash_cell} must be >= query_cutoff * max_sigma "
                f"= {self.query_cutoff * self.max_sigma:.4g}"
            )
        # Match and merge search the 2x2x2 cells nearest a point: enough within half a cell.
        for key in ("match_radius", "merge_radius"):
            if getattr(self, key) > 0.5 * self.hash_cell + 1e-9:
                raise ConfigError(f"{prefix}{key}: {getattr(self, key)} must not exceed hash_cell / 2")
        if self.prune_logodds > self.logodds_max:
            raise ConfigError(f"{prefix}prune_logodds: {self.prune_logodds} is above logodds_max")
