#!/usr/bin/env python3
"""MCAP export of a 120-frame session: genhoi's compiled CDR encoder against mcap_ros2's, same process.

Builds every message of one ``write_mcap`` session (text, URDF, /tf_static, then per frame
JointState, PoseStamped, /tf and the MarkerArray) from a generated sequence, then times:

* ``mcap_ros2``: its dynamic encoder (``serialize_dynamic``), the encoder genhoi used before;
* ``genhoi cdr, lists``: ``genhoi_core.export.cdr.compile_encoder`` on the same dicts (same bytes,
  checked here too), marker points and colours as lists of dicts, as mcap_ros2 takes them;
* ``genhoi cdr``: the same encoder on the dicts ``write_mcap`` builds, where marker points and
  colours are ``(n, 3)`` / ``(n, 4)`` arrays copied as one block;
* ``write_mcap``: the whole file (message dicts + encoding + zstd chunks), for scale.

Prints medians over ``--repeats`` runs (after one warm-up), the ratio to the mcap_ros2
baseline and the load average.

    .venv/bin/python benchmarks/bench_mcap.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from genhoi_core.data.generator import generate_sequence  # noqa: E402
from genhoi_core.export import mcap_writer as mw  # noqa: E402
from genhoi_core.export.cdr import as_dict_lists, compile_encoder  # noqa: E402


class _Recorder:
    """Stands in for the session writer: keeps (type, message) instead of writing them."""

    def __init__(self, *_):
        self.messages, self.types, self.mcap = [], {}, self

    def add_channel(self, topic, type_name, qos_yaml):
        self.types[topic] = type_name

    def write(self, topic, message, time_ns, sequence=0):
        self.messages.append((self.types[topic], message))

    def add_metadata(self, *_):
        pass

    def finish(self):
        pass


def session_messages(seq) -> list[tuple[str, dict]]:
    recorder = _Recorder()
    real, mw._SessionWriter = mw._SessionWriter, lambda *_: recorder
    try:
        with tempfile.TemporaryDirectory() as folder:
            mw.write_mcap(seq, Path(folder) / "x.mcap")
    finally:
        mw._SessionWriter = real
    return recorder.messages


def _median_s(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    from mcap_ros2._dynamic import serialize_dynamic

    seq = generate_sequence(0, interaction="lift_carry", split="seen")
    messages = session_messages(seq)
    listed = [(t, as_dict_lists(t, m, mw.MSG_DEFINITIONS)) for t, m in messages]
    types = sorted({t for t, _ in messages})
    reference = {t: serialize_dynamic(t, mw.concatenated_definition(t))[t] for t in types}
    ours = {t: compile_encoder(t, mw.MSG_DEFINITIONS) for t in types}
    mismatched = sum(reference[t](listed_m) != ours[t](m) for (t, m), (_, listed_m) in zip(messages, listed))

    baseline = _median_s(lambda: [reference[t](m) for t, m in listed], args.repeats)
    compiled_lists = _median_s(lambda: [ours[t](m) for t, m in listed], args.repeats)
    compiled = _median_s(lambda: [ours[t](m) for t, m in messages], args.repeats)
    with tempfile.TemporaryDirectory() as folder:
        whole = _median_s(lambda: mw.write_mcap(seq, Path(folder) / "s.mcap"), args.repeats)
    load = os.getloadavg()[0]
    print(f"MCAP session of {seq.num_frames} frames: {len(messages)} messages, "
          f"{sum(len(ours[t](m)) for t, m in messages) / 1024:.0f} KiB of CDR; "
          f"{mismatched} of them differ from mcap_ros2's bytes")
    print(f"  mcap_ros2 encoder   {baseline:6.3f} s  (x1.00)")
    print(f"  genhoi cdr, lists   {compiled_lists:6.3f} s  (x{compiled_lists / baseline:.2f} of mcap_ros2)")
    print(f"  genhoi cdr encoder  {compiled:6.3f} s  (x{compiled / baseline:.2f} of mcap_ros2, "
          f"{baseline / compiled:.1f}x faster)")
    print(f"  write_mcap (whole file, genhoi encoder)  {whole:6.3f} s")
    print(f"(medians of {args.repeats} runs; load average {load:.1f} on {os.cpu_count()} CPUs)")
    return 1 if mismatched else 0


if __name__ == "__main__":
    raise SystemExit(main())
