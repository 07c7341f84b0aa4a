# SPDX-License-Identifier: Apache-2.0
"""launch_testing test of launch/genhoi.launch.py (needs a full ROS 2 install).

Run with ``launch_test tests/test_launch.py`` or ``pytest tests/test_launch.py``
(launch_testing's pytest plugin) where launch, launch_ros, launch_testing and
robot_state_publisher are installed. The PyPI ROS wheels this repository's
venv uses have none of them, so there the module is skipped; the same nodes
are covered by tests/test_ros_nodes.py through ``genhoi bringup``.

Starts the launch file with a test params file (5 DDIM steps, no streaming),
sends one goal from a client node while it runs, then checks that every
process exited cleanly after the launch shut down.
"""

import os
import tempfile
import time
import unittest

import pytest

launch_testing = pytest.importorskip(
    "launch_testing",
    reason="launch_testing is not installed here (PyPI ROS wheels lack it); run with a full ROS 2 install")

from ament_index_python.packages import get_package_share_directory, PackageNotFoundError  # noqa: E402, I100
import launch  # noqa: E402
from launch.actions import IncludeLaunchDescription  # noqa: E402
from launch.launch_description_sources import PythonLaunchDescriptionSource  # noqa: E402
import launch_testing.actions  # noqa: E402
import launch_testing.asserts  # noqa: E402
import rclpy  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402

# Run directly with ``launch_test`` no conftest.py isolates the ROS graph: keep this
# test's nodes off the default domain (and other hosts) unless the caller chose one.
# Set before rclpy.init and before launch spawns the nodes, which inherit it.
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

TEST_PARAMS = """\
generator:
  ros__parameters:
    sampler_steps: 5
    stream: false
replay:
  ros__parameters:
    dynamic: false
"""


@pytest.mark.launch_test
def generate_test_description():
    share = get_package_share_directory("genhoi_ros")
    params = tempfile.NamedTemporaryFile("w", suffix=".yaml", prefix="genhoi_launch_test_", delete=False)
    with params:
        params.write(TEST_PARAMS)
    try:  # optional: without it the generator publishes /robot_description itself
        get_package_share_directory("robot_state_publisher")
        use_robot_state_publisher = "true"
    except PackageNotFoundError:
        use_robot_state_publisher = "false"
    genhoi = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(os.path.join(share, "launch", "genhoi.launch.py")),
        launch_arguments={"params_file": params.name, "use_rviz": "false",
                          "use_robot_state_publisher": use_robot_state_publisher}.items())
    return launch.LaunchDescription([genhoi, launch_testing.actions.ReadyToTest()]), {"params_file": params.name}


class TestGenerateWhileLaunched(unittest.TestCase):

    @classmethod
    def setUpClass(cls):
        rclpy.init()
        cls.node = rclpy.create_node("genhoi_launch_test_client")

    @classmethod
    def tearDownClass(cls):
        cls.node.destroy_node()
        rclpy.shutdown()

    def _spin_until(self, future, timeout):
        deadline = time.monotonic() + timeout
        while not future.done() and time.monotonic() < deadline:
            rclpy.spin_once(self.node, timeout_sec=0.1)
        self.assertTrue(future.done(), f"no answer within {timeout} s")
        return future.result()

    def test_generator_serves_a_goal(self):
        from action_msgs.msg import GoalStatus
        from genhoi_msgs.action import GenerateHOI
        import trimesh

        from genhoi_core.geometry.mesh import ObjectMesh
        from genhoi_ros.conversions import mesh_to_msg, msg_to_sequence

        client = ActionClient(self.node, GenerateHOI, "/generator/generate")
        self.assertTrue(client.wait_for_server(timeout_sec=120.0), "the generator's action server never appeared")
        box = trimesh.creation.box(extents=(0.3, 0.3, 0.3))
        goal = GenerateHOI.Goal(text="lift the box", num_frames=40, seed=-1, guidance=-1,
                                object_mesh=mesh_to_msg(ObjectMesh.from_arrays(box.vertices, box.faces)))
        handle = self._spin_until(client.send_goal_async(goal), 30.0)
        self.assertTrue(handle.accepted)
        response = self._spin_until(handle.get_result_async(), 120.0)
        self.assertEqual(response.status, GoalStatus.STATUS_SUCCEEDED, response.result.error_message)
        self.assertEqual(msg_to_sequence(response.result.trajectory).num_frames, 40)

    def test_generator_logs_readiness(self, proc_output):
        proc_output.assertWaitFor("genhoi generator ready", timeout=120)


@launch_testing.post_shutdown_test()
class TestCleanShutdown(unittest.TestCase):

    def test_exit_codes(self, proc_info, params_file):
        os.unlink(params_file)
        launch_testing.asserts.assertExitCodes(proc_info)
