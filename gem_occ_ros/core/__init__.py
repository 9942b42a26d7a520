"""gem_occ_ros.core."""
