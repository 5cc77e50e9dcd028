#!/usr/bin/env python3
"""Independent AEDAT 4.0 reference decoder: the PyPI `aedat` package (neuromorphicsystems,
Rust + numpy), used to produce the expected values of the Rust reader's field-recording test
and as the speed baseline it is compared with.

Usage: python3 tools/py/aedat_reference.py FILE [FILE...]

Prints one JSON line per file:
  {"file", "events", "first_t", "last_t", "sum_x", "sum_y", "on", "seconds"}
where the sums run over the events of the file's first event stream (lowest stream id whose
type is "events", the stream evcatch's reader delivers), `on` counts ON events, and
`seconds` is the wall time of the decode loop (opening the file, decoding every packet and
summing the events; interpreter start-up and the import are left out).

Needs aedat and numpy: `pip install -r tools/py/requirements.txt` (aedat 2.3.0, numpy 2.x).
"""

import json
import os
import sys
import time

import aedat
import numpy as np


def summarise(path: str) -> dict:
    start = time.perf_counter()
    decoder = aedat.Decoder(path)
    # Only the first event stream: a multi-camera file would otherwise interleave two
    # time bases, and the Rust reader delivers that one stream alone.
    event_ids = sorted(i for i, s in decoder.id_to_stream().items() if s.get("type") == "events")
    if not event_ids:
        raise SystemExit(f"{path}: no event stream")
    stream_id = event_ids[0]
    events = 0
    first_t = None
    last_t = None
    sum_x = 0
    sum_y = 0
    on = 0
    for packet in decoder:
        if packet["stream_id"] != stream_id or "events" not in packet:
            continue
        ev = packet["events"]
        n = len(ev)
        if n == 0:
            continue
        if first_t is None:
            first_t = int(ev["t"][0])
        last_t = int(ev["t"][-1])
        events += n
        # uint64 accumulators: exact for any realistic file, and Python ints afterwards.
        sum_x += int(ev["x"].sum(dtype=np.uint64))
        sum_y += int(ev["y"].sum(dtype=np.uint64))
        on += int(np.count_nonzero(ev["on"]))
    seconds = time.perf_counter() - start
    return {
        "file": os.path.basename(path),
        "events": events,
        "first_t": first_t,
        "last_t": last_t,
        "sum_x": sum_x,
        "sum_y": sum_y,
        "on": on,
        "seconds": round(seconds, 6),
    }


def main(argv: list) -> int:
    if len(argv) < 2:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    for path in argv[1:]:
        print(json.dumps(summarise(path)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
