# The building-level graph of the GEM-Occ hierarchical memory.
std_msgs/Header header
uint32 active_submap
Submap[] submaps
SubmapEdge[] edges
