# SPDX-License-Identifier: Apache-2.0
"""genhoi_ros: the ROS 2 layer of genhoi (nodes, launch helpers, conversions).

Everything ROS-specific lives here; the algorithm lives in the ROS-free
``genhoi_core``. ``genhoi_ros.conversions`` is the one place where genhoi_core
types become ROS messages and back.
"""

__version__ = "0.1.0"
