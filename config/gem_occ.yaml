# GEM-Occ parameters (ROS 2 parameters file; also read by MapperConfig.from_yaml and gem-occ replay).
gem_occ:
  ros__parameters:
    cameras: ["camera"]            # camera namespaces; same stamp across cameras = one pano-centric group
    pose_source: topic             # topic (<cam>/pose PoseStamped) | odom (<cam>/pose Odometry) | tf (map -> image frame_id)
    map_frame: map
    map_dir: maps                  # save_map / load_map paths resolve under it (relative to the working dir)
    publish_rate: 1.0              # Hz of gem_occ/occupied_voxels and the submap graph; 0 = off
    mapper:                        # memory core (GEM-Occ App. B); descriptions and ranges: gem_occ_ros/core/config.py
      max_range: 5.0
      min_range: 0.05
      pixel_stride: 1
      footprint_scale: 1.0
      noise_model: quadratic
      noise_a: 0.002
      noise_b: 0.002
      use_predicted_sigma: true
      min_sigma: 0.015
      min_sigma_par: 0.009
      thin_axis: normal
      normal_px: 3
      max_sigma: 0.033
      tau_m: 9.0
      match_radius: 0.03
      decay: 0.98
      dl_occ: 0.85
      dl_free: 0.4
      logodds_min: -2.0
      logodds_max: 3.5
      insert_voxel: 0.03
      hash_cell: 0.1
      free_margin: 3.0
      free_carve_margin: 2.0
      free_min_beta: 0.05
      free_window: 3
      free_voxel: 0.1
      free_min_count: 1
      maintenance_period: 5
      maintenance_budget: 20000
      merge_radius: 0.03
      merge_mahalanobis: 4.0
      tau_sem: 0.5
      prune_logodds: -1.0
      prune_free_count: 5
      prune_entropy: 0.95
      prune_min_obs: 3
      tau_occ: 0.45
      box_sample_resolution: 0.05  # coarser box queries are evaluated on sub-cells of this size
      query_cutoff: 3.0
      num_threads: 2                # numba threads; OpenMP waits passively (gem_occ_ros/__init__.py)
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
    hierarchy:                     # local cache, room submaps, building graph; see docs/hierarchy.md
      enabled: true                # false = one flat Gaussian store (to measure the difference)
      segment_period: 10           # observations between room re-segmentations
      segment_min_growth: 0.0      # ...only if the cache's free space grew by this share since the last (0 = always)
      segment_lag: 5               # observations from reading the map for a re-segmentation to applying it
      worker_thread: true          # compute re-segmentations and leaving submaps' compaction on worker threads
      segment_voxel: 0.2           # m: segmentation grid voxel (multiple of mapper.free_voxel)
      door_width: 1.1              # m: openings narrower than this separate rooms
      min_room_area: 1.0           # m^2: smaller room cores are absorbed
      min_opening_voxels: 4        # shared free voxels that make an opening (edge)
      wall_min_logodds: 0.0        # Gaussians above this log-odds are wall evidence
      max_grid_voxels: 40000000    # cap of the segmentation grid
      level_tolerance: 1.0         # m: floors closer than this share a floor level
      deactivate_after: 6          # observations without evidence before a submap leaves the cache
      deactivate_after_max: 48     # paging hysteresis: back within this many observations, it lingers 2x (up to this)
      deactivate_per_frame: 1      # at most this many submaps leave the cache per observation (0 = all)
      activate_fraction: 0.05      # share of a frame's points that pages an inactive submap in
      fuse_glimpses: false         # fuse a glimpse of an inactive submap into it, in place (else free space only)
      ray_samples: 3               # points per sampled ray that mark touched submaps
      compact_on_deactivate: true  # merge / prune a submap when it leaves the cache
      compact_merge_scale: 0.5     # merge radius / overlap factor of that pass (1 = the flat maintenance merge)
      float16: true                # compact encoding of inactive submaps
      memory_budget_mb: 0.0        # MB; 0 = no budget
      budget_policy: offload       # offload | coarsen
      offload_dir: ""              # empty = a temporary folder
      query_margin: 0.15           # m: queries visit submaps whose bounds + margin contain them
      lod_voxel: 0.2               # m: level-of-detail summary voxel of inactive submaps (0 = none)
      lod_refresh: query           # query | observation: when stale summaries are recomputed
      lod_queries: true            # box queries at resolution >= lod_voxel read inactive submaps from it
    node:
      queue_size: 4                # frames waiting for the worker
      queue_policy: drop_oldest    # drop_oldest | keep_latest
      sync_slop: 0.02              # s: approximate stamp match after the exact one
      sync_timeout: 0.5            # s: wait for pose / TF / camera_info, then drop (counted)
      optional_timeout: 0.1        # s: wait for depth / semantic, then go on without
      stream_idle_timeout: 2.0     # s: a stream silent this long is not waited for
      camera_info_latest: true     # use the newest camera_info when none matches the stamp
      max_pending: 30              # images per camera waiting for their streams
      tf_cache_time: 10.0          # s of /tf history (/tf_static never expires)
      tf_tolerance: 0.0            # s a stamp may lie outside the /tf history (nearest transform used)
      input_reliability: best_effort   # best_effort (sensor data) | reliable
      input_depth: 5
      image_transport: ["raw"]     # raw (<cam>/image) | compressed (<cam>/image/compressed); one entry or one per camera
      depth_transport: ["raw"]     # raw (<cam>/depth) | compressedDepth (<cam>/depth/compressedDepth)
      depth_scale: 1000.0          # units per metre of 16UC1 depth (REP 118: millimetres)
      label_map: ""                # YAML label map onto the 11 classes (config/label_maps/nyu40.yaml); "" = none
      publish_scope: local         # local | submap | map
      publish_resolution: 0.05     # m
      local_radius: 4.0            # m half-width of the local scope around the camera
      max_publish_cells: 1000000
      grid_scope: local            # gem_occ/occupancy_grid: local (local_radius) | map | off
      grid_period: 5.0             # s between two grids; 0 = with every cloud
      grid_resolution: 0.05        # m
      grid_min_z: 0.1              # m: height band projected into the grid (map frame)
      grid_max_z: 1.8
      diagnostics_period: 1.0      # s
      warn_period: 5.0             # s between repeats of one warning
      max_query_cells: 4000000     # query_occupancy refuses larger requests
      max_waiting_queries: 16      # query_occupancy calls in line; more are answered "busy" at once
      query_wait_timeout: 10.0     # s a call may wait for its turn before it is answered "busy"
      read_view_hold: 2.0          # s after a query during which each frame leaves a copy for readers; 0 = none
      query_threads: 1             # kernel threads of a query_occupancy call / the cloud; 1 = no wait for the worker
      gil_switch_interval: 0.001   # s; Python's GIL switch interval in the node process (Python's own: 0.005)
      autosave_period: 0.0         # s; 0 = never
      autosave_on_shutdown: false
      autosave_path: autosave.gemocc   # relative to map_dir
      autosave_keep: 3             # snapshots kept (autosave_path, .1, .2 ...)
      resume: false                # at start, load the newest valid snapshot
      max_pose_speed: 10.0         # m/s; a faster pose jump is rejected (0 = no check)
      stamp_backwards: reject      # reject | reset (clear the map and TF history) for a frame older than the newest
