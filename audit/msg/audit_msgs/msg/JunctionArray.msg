std_msgs/Header header
audit_msgs/Junction[] junctions
