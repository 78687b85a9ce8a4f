uint32 id
bool signalized
geometry_msgs/Polygon polygon   # map frame, z ignored
