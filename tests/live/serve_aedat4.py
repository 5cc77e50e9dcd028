"""Serves an AEDAT 4.0 recording with dv-processing's own NetworkWriter on 127.0.0.1:PORT, for
tests/live.rs and `evcatch bench live`: the first half of its packets to the first client,
then the server goes away (a disconnect), then a new server on the same port serves the
second half to the next client (`--parts=1`: all of it to one client). Packets are paced at
`--speed=S` times the recording's speed (default 2), as a camera would send them; `--log=PATH`
writes one line per packet: CLOCK_MONOTONIC ns just before it was handed to the writer, and
its last event's timestamp.

Each half is served by a child process that ends with os._exit: NetworkWriter's destructor
blocks while a client is connected, and the end of a process is what a crashed or stopped DV
looks like to its clients anyway.

Prints one JSON line with what was sent, as dv-processing itself read the file: event count,
first and last timestamp, and the sums of t, x, y and polarity.

usage: serve_aedat4.py RECORDING PORT [TIMEOUT_S] [--parts=1|2] [--speed=S] [--log=PATH]
"""

import json
import os
import subprocess
import sys
import time

import dv_processing as dv


def option(name, default):
    for a in sys.argv[4:]:
        if a.startswith(f"--{name}="):
            return a[len(name) + 3:]
    return default


def read_batches(path):
    rec = dv.io.MonoCameraRecording(path)
    batches = []
    while rec.isRunning():
        b = rec.getNextEventBatch()
        if b is not None and len(b) > 0:
            batches.append(b)
    return rec.getEventResolution(), batches


def serve_part(path, port, part, timeout):
    deadline = time.monotonic() + timeout
    speed = float(option("speed", "2"))
    parts = int(option("parts", "2"))
    log_path = option("log", None)
    log = open(log_path, "a") if log_path else None
    resolution, batches = read_batches(path)
    if parts == 2:
        half = len(batches) // 2
        batches = batches[:half] if part == 0 else batches[half:]
    stream = dv.io.Stream.EventStream(0, "events", "evcatch-test", resolution)
    writer = dv.io.NetworkWriter("127.0.0.1", port, stream)
    while writer.getClientCount() == 0:
        if time.monotonic() > deadline:
            sys.exit("no client connected in time")
        time.sleep(0.01)
    t0 = None
    start = time.monotonic()
    for b in batches:
        first = b.getLowestTime()
        if t0 is None:
            t0 = first
        wait = (first - t0) * 1e-6 / speed - (time.monotonic() - start)
        if wait > 0:
            time.sleep(wait)
        if log:
            log.write(f"{time.monotonic_ns()} {b.getHighestTime()}\n")
        writer.writeEvents(b)
    while writer.getQueuedPacketCount() > 0:
        if time.monotonic() > deadline:
            sys.exit("packets still queued at the deadline")
        time.sleep(0.01)
    # Give the last packets time to leave the socket; the process end closes it.
    time.sleep(0.3)
    sys.stdout.flush()
    if log:
        log.close()
    os._exit(0)


def main():
    path, port = sys.argv[1], int(sys.argv[2])
    timeout = float(sys.argv[3]) if len(sys.argv) > 3 else 30.0
    part = option("part", None)
    if part is not None:
        serve_part(path, port, int(part), timeout)
        return
    _, batches = read_batches(path)
    sent = {"events": 0, "first_t_us": None, "last_t_us": None,
            "sum_t": 0, "sum_x": 0, "sum_y": 0, "sum_p": 0}
    for b in batches:
        a = b.numpy()
        sent["events"] += len(a)
        if sent["first_t_us"] is None:
            sent["first_t_us"] = int(a["timestamp"][0])
        sent["last_t_us"] = int(a["timestamp"][-1])
        sent["sum_t"] += int(a["timestamp"].astype("int64").sum())
        sent["sum_x"] += int(a["x"].astype("int64").sum())
        sent["sum_y"] += int(a["y"].astype("int64").sum())
        sent["sum_p"] += int(a["polarity"].astype("int64").sum())
    for part in range(int(option("parts", "2"))):
        subprocess.run([sys.executable, __file__, path, str(port), str(timeout)]
                       + [a for a in sys.argv[4:]] + [f"--part={part}"],
                       check=True, timeout=timeout)
    print(json.dumps(sent), flush=True)


if __name__ == "__main__":
    main()
