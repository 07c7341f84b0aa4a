# A set of transforms (the message of /tf and /tf_static).
geometry_msgs/TransformStamped[] transforms
