"""Pictures of maps: a top-down semantic view and a horizontal slice (``gem-occ view``)."""

from gem_occ_ros.viz.map_picture import map_grid, render_map_picture

__all__ = ["map_grid", "render_map_picture"]
