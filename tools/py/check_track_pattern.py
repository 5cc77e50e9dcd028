#!/usr/bin/env python3
"""Cross-language proof: subscribe to a live evcatch `track` channel from Python and check
every field of every sample against the test pattern of `evcatch probe pub track`.

Usage: check_track_pattern.py --instance I --prefix P --root DIR --count N [--timeout S]

The pattern (tools/src/pattern.rs, restated here independently) for sample i:
  sequence = i, trajectory_id = i // 10 + 1, sampling = i % 6, flags = i % 8,
  t_us = stamp.data_time_us = 1_000_000 + 1000 i, dt_us = 0 if i % 10 == 0 else 1000,
  x_px = 0.5 i, y_px = 240 - 0.25 i, padding zero,
  and publish_time_ns is a CLOCK_MONOTONIC time not after this process's receive time.
Prints one line per problem and exits 1 on any; prints "N samples ok" and exits 0 otherwise.
"""

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import iceoryx2 as iox2  # noqa: E402
from evcatch_schema import TrackSample  # noqa: E402


def expected(i: int) -> dict:
    return {
        "sequence": i,
        "trajectory_id": i // 10 + 1,
        "sampling": i % 6,
        "flags": i % 8,
        "t_us": 1_000_000 + 1000 * i,
        "dt_us": 0 if i % 10 == 0 else 1000,
        "x_px": 0.5 * i,
        "y_px": 240.0 - 0.25 * i,
    }


def check(s: TrackSample, received_ns: int) -> list:
    i = s.sequence
    problems = []
    for name, want in expected(i).items():
        got = getattr(s, name)
        if got != want:
            problems.append(f"sample {i}: {name} = {got}, expected {want}")
    if s.stamp.data_time_us != 1_000_000 + 1000 * i:
        problems.append(f"sample {i}: stamp.data_time_us = {s.stamp.data_time_us}")
    if not 0 < s.stamp.publish_time_ns <= received_ns:
        problems.append(f"sample {i}: publish_time_ns {s.stamp.publish_time_ns} not before receive {received_ns}")
    if list(s._pad) != [0, 0]:
        problems.append(f"sample {i}: padding {list(s._pad)} not zero")
    return problems


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instance", required=True)
    ap.add_argument("--prefix", required=True)
    ap.add_argument("--root", required=True)
    ap.add_argument("--count", type=int, required=True)
    ap.add_argument("--timeout", type=float, default=20.0)
    a = ap.parse_args()

    iox2.set_log_level_from_env_or(iox2.LogLevel.Warn)
    config = iox2.config.default()
    config.global_cfg.prefix = iox2.FileName.new(a.prefix)
    root = a.root if a.root.endswith("/") else a.root + "/"
    config.global_cfg.root_path = iox2.Path.new(root)
    node = iox2.NodeBuilder.new().config(config).create(iox2.ServiceType.Ipc)
    deadline = time.monotonic() + a.timeout
    while True:
        try:
            service = (
                node.service_builder(iox2.ServiceName.new(f"{a.instance}/track"))
                .publish_subscribe(TrackSample)
                .open()
            )
            break
        except iox2.PublishSubscribeOpenError as e:
            # The publisher may not have created the channel yet; anything but absence is fatal.
            if "DoesNotExist" not in repr(e) or time.monotonic() > deadline:
                print(f"cannot open {a.instance}/track: {e!r}")
                return 1
            time.sleep(0.01)
    subscriber = service.subscriber_builder().create()
    print("subscribed", flush=True)

    seen, problems = 0, []
    while seen < a.count and time.monotonic() < deadline:
        sample = subscriber.receive()
        if sample is None:
            time.sleep(0.001)
            continue
        s = sample.payload().contents
        problems += check(s, time.monotonic_ns())
        if s.sequence != seen:
            problems.append(f"expected sample {seen}, got {s.sequence}")
        seen += 1
        del sample

    if seen < a.count:
        problems.append(f"received {seen} of {a.count} samples within {a.timeout} s")
    for p in problems:
        print(p)
    if problems:
        return 1
    print(f"{seen} samples ok")
    return 0


if __name__ == "__main__":
    sys.exit(main())
