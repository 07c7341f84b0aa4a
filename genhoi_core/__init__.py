"""genhoi_core: text + object mesh -> 4D human-object interaction (GenHOI), ROS-free.

Stage 1 (Object-AnchorNet) places the object at K human keyframes; stage 2
(ContactDM) diffuses the dense sequence. Nothing here imports rclpy.
"""

__version__ = "0.1.0"
