"""ROS overhead: the GenerateHOI action round trip against a direct pipeline call.

    .venv/bin/python benchmarks/bench_ros.py [--repeats 3] [--steps 5] [--weights DIR]

In one process and on the same pipeline object, box mesh, seeds and sampler:

* ``direct``: median wall time of ``GenHOIPipeline.generate`` (120 frames), run
  on a plain worker thread, as the node runs it on an executor thread. (torch's
  intra-op thread count set in the main thread does not carry over to threads
  started later; on an oversubscribed CPU a 2-thread main-thread run was
  measured 5-10x slower than the same call on a worker thread, so comparing
  main-thread calls with the node would measure that, not ROS);
* ``action``: median wall time from ``send_goal_async`` to the result, through a
  generator node and a client node on one MultiThreadedExecutor (Fast DDS,
  localhost; goal mesh, feedback per step, result with the trajectory); the
  ratio action / direct is the ROS overhead;
* the conversion cost of a 120-frame trajectory: ``sequence_to_msg``,
  ``msg_to_sequence`` and rclpy CDR ``serialize_message`` (median, microseconds).

Weights: ``--weights``, else genhoi_core/weights, else freshly initialised small
networks (timings of the same architecture). No timing is asserted anywhere.
"""

from __future__ import annotations

import argparse
import os
import statistics
import threading
import time
import timeit

import torch
import trimesh

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import rclpy  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402

from genhoi_core.geometry.mesh import ObjectMesh  # noqa: E402
from genhoi_core.models.guidance import GuidanceConfig  # noqa: E402
from genhoi_core.pipeline import DEFAULT_WEIGHTS_DIR, GenHOIPipeline, SamplerOptions  # noqa: E402
from genhoi_ros.conversions import mesh_to_msg, msg_to_sequence, sequence_to_msg  # noqa: E402
from genhoi_ros.generator_node import GeneratorNode  # noqa: E402
from genhoi_msgs.action import GenerateHOI  # noqa: E402

TEXT = "lift the box and put it down"


def _pipeline(weights: str | None) -> tuple[GenHOIPipeline, str]:
    if weights or (DEFAULT_WEIGHTS_DIR / "anchornet_small").is_dir():
        return GenHOIPipeline.from_pretrained(weights), weights or str(DEFAULT_WEIGHTS_DIR)
    from genhoi_core.models.anchornet import AnchorNet, AnchorNetConfig
    from genhoi_core.models.contactdm import ContactDM, ContactDMConfig
    from genhoi_core.representation import FEATURE_DIM, FeatureNormalizer

    torch.manual_seed(0)

    def norm():
        return FeatureNormalizer(mean=torch.zeros(FEATURE_DIM), std=torch.ones(FEATURE_DIM))

    return GenHOIPipeline(anchornet=AnchorNet(AnchorNetConfig.small()), contactdm=ContactDM(ContactDMConfig.small()),
                          contactdm_normalizer=norm(), prior=ContactDM(ContactDMConfig.without_contact_awareness()),
                          prior_normalizer=norm()), "untrained small networks"


def _median_us(fn, number: int) -> float:
    return statistics.median(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--steps", type=int, default=5, help="DDIM steps (the same in both paths)")
    parser.add_argument("--weights", default=None)
    args = parser.parse_args()
    pipeline, source = _pipeline(args.weights)
    box = trimesh.creation.box(extents=(0.3, 0.3, 0.3))
    mesh = ObjectMesh.from_arrays(box.vertices, box.faces, name="box")
    sampler = SamplerOptions(name="ddim", steps=args.steps, guidance=GuidanceConfig(enabled=True))

    direct, results = [], []

    def call(seed):
        start = time.perf_counter()
        results.append(pipeline.generate(TEXT, mesh, seed=seed, sampler=sampler).sequence)
        direct.append(time.perf_counter() - start)

    for seed in range(-1, args.repeats):  # seed -1: warm-up on a worker thread
        worker = threading.Thread(target=call, args=(max(seed, 0),))
        worker.start()
        worker.join()
    direct, seq = direct[1:], results[-1]

    context = rclpy.Context()
    rclpy.init(context=context)
    generator = GeneratorNode(pipeline=pipeline, context=context, parameter_overrides=[
        Parameter("sampler_steps", value=args.steps), Parameter("guidance", value=True),
        Parameter("stream", value=False)])
    client_node = Node("bench_client", context=context)
    executor = MultiThreadedExecutor(num_threads=4, context=context)
    executor.add_node(generator)
    executor.add_node(client_node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    client = ActionClient(client_node, GenerateHOI, "/generator/generate")
    assert client.wait_for_server(timeout_sec=30.0), "action server not discovered"
    goal_mesh = mesh_to_msg(mesh)
    action = []
    try:
        for seed in range(-1, args.repeats):  # seed -1: one warm-up round trip
            goal = GenerateHOI.Goal(text=TEXT, object_mesh=goal_mesh, num_frames=120, seed=max(seed, 0), guidance=1)
            start = time.perf_counter()
            future = client.send_goal_async(goal, feedback_callback=lambda _: None)
            while not future.done():
                time.sleep(0.0005)
            result_future = future.result().get_result_async()
            while not result_future.done():
                time.sleep(0.0005)
            if seed >= 0:
                action.append(time.perf_counter() - start)
            assert result_future.result().result.error_code == 0, result_future.result().result.error_message
    finally:
        executor.shutdown(timeout_sec=5.0)
        generator.destroy_node()
        client_node.destroy_node()
        context.try_shutdown()

    msg = sequence_to_msg(seq)
    to_msg_us = _median_us(lambda: sequence_to_msg(seq), 200)
    from_msg_us = _median_us(lambda: msg_to_sequence(msg), 200)
    cdr_us = _median_us(lambda: serialize_message(msg), 200)
    d, a = statistics.median(direct), statistics.median(action)
    print(f"weights: {source}; DDIM-{args.steps} + guidance, 120 frames; both paths on worker threads")
    print(f"direct pipeline call : {d * 1000:8.1f} ms (median of {args.repeats})")
    print(f"action round trip    : {a * 1000:8.1f} ms (median of {args.repeats})")
    print(f"ratio action/direct  : {a / d:8.3f}  (overhead {(a - d) * 1000:+.1f} ms)")
    print(f"sequence_to_msg      : {to_msg_us:8.1f} us (120 frames)")
    print(f"msg_to_sequence      : {from_msg_us:8.1f} us")
    print(f"serialize_message    : {cdr_us:8.1f} us ({len(serialize_message(msg)) / 1024:.0f} KiB CDR)")


if __name__ == "__main__":
    main()
