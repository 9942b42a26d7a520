"""gem_occ_ros.data."""
