"""Serves an AEDAT 4.0 recording with dv-processing's own NetworkWriter on 127.0.0.1:PORT, for
tests/live.rs: the first half of its packets to the first client, then the server goes away
(a disconnect), then a new server on the same port serves the second half to the next client.
Packets are paced at twice the recording's speed, as a camera would send them.

Each half is served by a child process that ends with os._exit: NetworkWriter's destructor
blocks while a client is connected, and the end of a process is what a crashed or stopped DV
looks like to its clients anyway.

Prints one JSON line with what was sent, as dv-processing itself read the file: event count,
first and last timestamp, and the sums of t, x, y and polarity.

usage: serve_aedat4.py RECORDING PORT [TIMEOUT_S]
"""

import json
import os
import subprocess
import sys
import time

import dv_processing as dv

SPEED = 2.0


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
    resolution, batches = read_batches(path)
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
        wait = (first - t0) * 1e-6 / SPEED - (time.monotonic() - start)
        if wait > 0:
            time.sleep(wait)
        writer.writeEvents(b)
    while writer.getQueuedPacketCount() > 0:
        if time.monotonic() > deadline:
            sys.exit("packets still queued at the deadline")
        time.sleep(0.01)
    # Give the last packets time to leave the socket; the process end closes it.
    time.sleep(0.3)
    sys.stdout.flush()
    os._exit(0)


def main():
    path, port = sys.argv[1], int(sys.argv[2])
    timeout = float(sys.argv[3]) if len(sys.argv) > 3 else 30.0
    if len(sys.argv) > 4 and sys.argv[4].startswith("--part="):
        serve_part(path, port, int(sys.argv[4][len("--part="):]), timeout)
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
    for part in (0, 1):
        subprocess.run([sys.executable, __file__, path, str(port), str(timeout), f"--part={part}"],
                       check=True, timeout=timeout)
    print(json.dumps(sent), flush=True)


if __name__ == "__main__":
    main()
