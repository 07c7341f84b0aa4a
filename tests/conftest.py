"""Shared pytest setup for genhoi.

ROS graph isolation: every pytest process gets its own DDS domain (derived from
its pid), discovery limited to this host and the Fast DDS RMW, so parallel test
runs, other developers' nodes and a live ROS 2 system on the same network never
see each other's topics. These are set at import time, before any test creates
an rclpy context (rcl reads them at init).
"""

from __future__ import annotations

import os

import pytest

ROS_TEST_DOMAIN_ID = 1 + os.getpid() % 100  # 1..100: inside Fast DDS's safe 0..101 range
os.environ["ROS_DOMAIN_ID"] = str(ROS_TEST_DOMAIN_ID)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["RMW_IMPLEMENTATION"] = "rmw_fastrtps_cpp"


def import_rclpy():
    """rclpy, or skip the test with the reason when it cannot be imported.

    On CI (``CI`` set) a missing rclpy is a failure instead: bootstrap installs it.
    """
    try:
        import rclpy
    except ImportError as err:
        reason = f"rclpy cannot be imported ({err}); run `make bootstrap` to install the ROS 2 wheels"
        if os.environ.get("CI"):
            pytest.fail(reason)
        pytest.skip(reason)
    return rclpy


@pytest.fixture
def ros_context():
    """A private, initialised rclpy Context, shut down after the test."""
    rclpy = import_rclpy()
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=ROS_TEST_DOMAIN_ID)
    try:
        yield context
    finally:
        context.try_shutdown()


@pytest.fixture
def graph(ros_context):
    """A test_ros_nodes.Graph (nodes on one spinning executor + an action client), closed after the test."""
    from test_ros_nodes import Graph

    g = Graph(ros_context)
    try:
        yield g
    finally:
        g.close()


@pytest.fixture(scope="session")
def data_dir(tmp_path_factory):
    """6 generated sequences + a random text-embedding cache (so MiniLM is never loaded)."""
    import json

    import torch
    from safetensors.torch import save_file

    from genhoi_core.data.build import build_dataset
    from genhoi_core.data.store import HOIStore

    path = tmp_path_factory.mktemp("tiny_data")
    build_dataset(path, num=6, seed=0, workers=1, progress=False)
    texts = HOIStore(path).all_texts()
    emb = torch.nn.functional.normalize(torch.randn(len(texts), 384, generator=torch.Generator().manual_seed(0)),
                                        dim=-1)
    save_file({"embeddings": emb}, str(path / "text_embeddings_minilm.safetensors"),
              metadata={"texts": json.dumps(texts), "encoder": "minilm"})
    return path
