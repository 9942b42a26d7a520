# A connection of two submaps in the building graph: a traversal or a shared opening.
uint32 from_id
uint32 to_id
geometry_msgs/Point doorway        # location of the shared opening / traversal crossing (map frame)
uint32 traversals                  # times the camera crossed between the two
