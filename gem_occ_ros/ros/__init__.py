"""gem_occ_ros.ros."""
