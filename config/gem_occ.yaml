# GEM-Occ parameters (ROS 2 parameters file; also read by MapperConfig.from_yaml and gem-occ replay).
gem_occ:
  ros__parameters:
    predictor:
      mode: oracle                 # rgbd | rgb | oracle
      weights: ""                  # empty = weights shipped in the package
      num_threads: 2
      net_width: 0                 # 0 = resolution the weights were trained at
      net_height: 0
      channels_last: false
      label_confidence: 0.9
      labelled_confidence: 1.0
      unlabelled_confidence: 0.3
      min_depth: 0.1
      max_depth: 10.0
      edge_threshold: 0.08
      min_support: 3
      max_rel_sigma: 0.5
      min_confidence: 0.0
