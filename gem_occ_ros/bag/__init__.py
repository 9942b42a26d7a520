"""gem_occ_ros.bag."""
