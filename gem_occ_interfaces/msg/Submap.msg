# One room-level submap of the GEM-Occ hierarchical memory (a node of the building graph).
uint32 id
geometry_msgs/Pose anchor          # anchor pose of the submap in the map frame
geometry_msgs/Point bounds_min     # axis-aligned bounds of its Gaussians (map frame, m)
geometry_msgs/Point bounds_max
int32 floor_level                  # 0 = ground floor
float32 explored_area              # m² of floor observed (free or occupied) in this submap
uint32 num_gaussians
builtin_interfaces/Time last_update
bool active                        # true while it receives evidence (part of the local cache)
