#!/usr/bin/env python3
"""Reconstruction guidance: genhoi's costs against the direct form, same process, same inputs.

The direct form (CHOIS's reading of the three costs) moves all 500 canonical object
points into the world for every frame and keeps all of them in the graph;
``genhoi_core.models.guidance.guidance_costs`` takes the hands into the object's
frame and keeps only the nearest point (and the points' heights) in the graph.
Times one cost-and-gradient evaluation (what each of the 5 iterations x 10 guided
steps of a DDIM-50 run does) for 1 and 4 candidates of 120 frames, median of
``--repeats`` x 20 calls, and prints the ratio genhoi / direct and the largest
difference of the costs and gradients (float64).

    .venv/bin/python benchmarks/bench_guidance.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from genhoi_core import representation as rep  # noqa: E402
from genhoi_core import skeleton  # noqa: E402
from genhoi_core.models.guidance import GuidanceConfig, guidance_costs  # noqa: E402
from genhoi_core.rotations import rot6d_to_matrix  # noqa: E402

_FRAMES = 120  # frames per candidate
_POINTS = 500  # canonical object points (the contact-aware FPS sample)
_CALLS = 20  # calls per timed repeat
_TOE_STANDING_HEIGHT = 0.024  # m; as in genhoi_core.models.guidance


def direct_costs(features, object_points, config):
    """The costs with every object point moved into the world and kept in the graph."""
    batch, frames, _ = features.shape
    joints = features[..., rep.JOINTS].reshape(batch, frames, 24, 3)
    rot = rot6d_to_matrix(features[..., rep.OBJECT_ROT6D])
    points = torch.einsum("btij,mj->btmi", rot, object_points) + features[..., rep.OBJECT_POS][:, :, None]
    hands = joints[:, :, [skeleton.LEFT_HAND, skeleton.RIGHT_HAND]]
    gap = torch.cdist(hands.reshape(-1, 2, 3), points.reshape(-1, object_points.shape[0], 3)).min(-1).values
    in_contact = (features[..., rep.CONTACTS][..., :2].detach() > config.contact_threshold).float()
    hand = (torch.relu(gap.reshape(batch, frames, 2) - config.hand_hinge_m) * in_contact).sum() \
        / in_contact.sum().clamp_min(1.0)
    toes = joints[:, :, [skeleton.LEFT_FOOT, skeleton.RIGHT_FOOT], 2].min(-1).values
    foot = (toes - _TOE_STANDING_HEIGHT).abs().mean()
    floor = torch.relu(-points[..., 2]).amax(-1).mean()
    return {"hand": hand, "foot": foot, "floor": floor}


def _cost_and_gradient(costs_fn, features, points, config):
    features = features.detach().clone().requires_grad_(True)
    costs = costs_fn(features, points, config)
    total = costs["hand"] + 0.5 * costs["foot"] + costs["floor"]
    (grad,) = torch.autograd.grad(total, features)
    return costs, grad


def _inputs(batch: int, dtype):
    generator = torch.Generator().manual_seed(batch)
    features = 0.3 * torch.randn(batch, _FRAMES, rep.FEATURE_DIM, generator=generator, dtype=dtype)
    features[..., rep.CONTACTS] = 1.0
    return features, 0.2 * torch.randn(_POINTS, 3, generator=generator, dtype=dtype)


def _median_ms(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(_CALLS):
            fn()
        times.append((time.perf_counter() - start) / _CALLS * 1000.0)
    return statistics.median(times)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    config = GuidanceConfig()
    for batch in (1, 4):
        features, points = _inputs(batch, torch.float64)
        (mine, grad), (direct, grad_direct) = (_cost_and_gradient(fn, features, points, config)
                                               for fn in (guidance_costs, direct_costs))
        cost_diff = max(abs(float((mine[k] - direct[k]).detach())) for k in mine)
        features, points = _inputs(batch, torch.float32)
        times = {name: _median_ms(lambda fn=fn: _cost_and_gradient(fn, features, points, config), args.repeats)
                 for name, fn in (("genhoi", guidance_costs), ("direct", direct_costs))}
        print(f"{batch} candidate(s): genhoi {times['genhoi']:6.2f} ms, direct {times['direct']:6.2f} ms, "
              f"ratio {times['genhoi'] / times['direct']:4.2f}; max difference: costs {cost_diff:.1e}, "
              f"gradient {float((grad - grad_direct).abs().max()):.1e} (float64)", flush=True)
    print(f"torch threads {torch.get_num_threads()}, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
