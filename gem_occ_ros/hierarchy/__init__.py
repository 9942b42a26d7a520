"""gem_occ_ros.hierarchy."""
