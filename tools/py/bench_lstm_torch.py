#!/usr/bin/env python3
"""PyTorch speed baseline for the Rust LSTM (services/predictor/src/lstm), on CPU.

Usage (from the repository root):
    python3 tools/py/bench_lstm_torch.py [--threads N] [--step-only | --epoch-only]
                                         [--sequences 5000] [--batch 32] [--hidden 350] [--seed 0]
Needs torch and numpy: `pip install -r tools/py/requirements.txt` (torch 2.15.0, numpy 2.4).

Prints one JSON line per benchmark:
  (a) {"bench": "lstm_step", "threads", "hidden", "p50_us", "p99_us", "mean_us"}
      One run-time step, batch 1: nn.LSTMCell(3, H) then nn.Linear(H, 2) on the new h, under
      torch.inference_mode(), float32. 2,000 warm-up steps, then 20,000 timed steps, each timed
      on its own with time.perf_counter_ns (the inputs are made beforehand; the state is carried
      from step to step as the predictor does).
  (b) {"bench": "lstm_epoch", "threads", "sequences", "batch", "hidden", "seconds", "padding_fraction"}
      One training epoch: N sequences with lengths uniform in [30, 250] (seeded), x ~ N(0, 1) [.., 3],
      targets ~ N(0, 1) [.., 2]; nn.LSTM(3, H, batch_first=True) + nn.Linear(H, 2) at every step,
      zero initial state, masked MSE = sum(mask * (pred - y)^2) / (2 * valid steps) per batch,
      Adam(lr=0.01), nn.utils.clip_grad_norm_(params, 1.0). Batches: sequences sorted by length,
      cut into batches of `--batch`, batch order shuffled (seeded); each batch padded to its
      longest sequence. `seconds` is the wall time of the epoch loop (forward, loss, backward,
      clip, Adam step for every batch); building the padded batch tensors is done before and
      not timed. padding_fraction = padded steps / (batch size x longest length), summed over batches.
`--threads` sets torch.set_num_threads (default 1) and torch.set_num_interop_threads.
`--omp-passive` sets OMP_WAIT_POLICY=PASSIVE before torch loads (OpenMP workers sleep instead of
spinning between parallel regions). On this 2-core machine, with --threads 2 and anything else
running (a cargo build), the default spinning made the epoch 2-5x slower than with one thread;
passive waiting avoids that. The chosen setting is printed on stderr; the JSON keys stay as above.
Run the baseline on an otherwise idle machine.
"""

import argparse
import json
import os
import sys
import time

if "--omp-passive" in sys.argv[1:]:
    os.environ["OMP_WAIT_POLICY"] = "PASSIVE"  # must be set before libgomp is loaded with torch

import numpy as np
import torch

INPUT, OUTPUT = 3, 2


def bench_step(threads: int, hidden: int, warmup: int = 2000, timed: int = 20000, seed: int = 0) -> dict:
    torch.manual_seed(seed)
    cell = torch.nn.LSTMCell(INPUT, hidden)
    head = torch.nn.Linear(hidden, OUTPUT)
    cell.eval()
    head.eval()
    n_inputs = 1024
    xs = [t.unsqueeze(0).contiguous() for t in torch.randn(n_inputs, INPUT)]  # each [1, 3]
    times = np.empty(timed, dtype=np.int64)
    with torch.inference_mode():
        h = torch.zeros(1, hidden)
        c = torch.zeros(1, hidden)
        for k in range(warmup):
            h, c = cell(xs[k % n_inputs], (h, c))
            out = head(h)
        clock = time.perf_counter_ns
        for k in range(timed):
            x = xs[k % n_inputs]
            t0 = clock()
            h, c = cell(x, (h, c))
            out = head(h)
            times[k] = clock() - t0
        assert torch.isfinite(out).all()
    us = times / 1000.0
    return {
        "bench": "lstm_step",
        "threads": threads,
        "hidden": hidden,
        "p50_us": round(float(np.percentile(us, 50)), 3),
        "p99_us": round(float(np.percentile(us, 99)), 3),
        "mean_us": round(float(us.mean()), 3),
    }


def load_dataset(path: str):
    """Sequences of an `evcatch dataset` CSV, encoded exactly as evcatch's trainer does
    (services/predictor/src/model.rs): inputs x/304, y/240, dt/1e5 µs (0 on the first
    step); targets (y_F - y)/240 and (t_F - t)/1e6 µs."""
    d = np.loadtxt(path, delimiter=",", skiprows=1, dtype=np.float64)
    traj = d[:, 0].astype(np.int64)
    cuts = np.flatnonzero(np.diff(traj)) + 1
    xs, ys = [], []
    for part in np.split(d, cuts):
        dt = part[:, 2].copy()
        dt[0] = 0.0
        xs.append(np.stack([part[:, 3] / 304.0, part[:, 4] / 240.0, dt / 1e5], axis=1).astype(np.float32))
        ys.append(np.stack([(part[:, 5] - part[:, 4]) / 240.0, (part[:, 6] - part[:, 1]) / 1e6], axis=1).astype(np.float32))
    return xs, ys


def bench_epoch(threads: int, sequences: int, batch: int, hidden: int, seed: int = 0, data: str = "") -> dict:
    rng = np.random.default_rng(seed)
    if data:
        xs, ys = load_dataset(data)
        lengths = np.array([len(x) for x in xs])
        sequences = len(xs)
    else:
        lengths = rng.integers(30, 250, size=sequences, endpoint=True)
        xs = [rng.standard_normal((n, INPUT), dtype=np.float32) for n in lengths]
        ys = [rng.standard_normal((n, OUTPUT), dtype=np.float32) for n in lengths]

    # Length buckets: sort by length, cut into batches, shuffle the batch order.
    order = np.argsort(lengths, kind="stable")
    groups = [order[i:i + batch] for i in range(0, sequences, batch)]
    rng.shuffle(groups)
    batches = []
    padded_steps = total_steps = 0
    for g in groups:
        t_max = int(lengths[g].max())
        x = np.zeros((len(g), t_max, INPUT), dtype=np.float32)
        y = np.zeros((len(g), t_max, OUTPUT), dtype=np.float32)
        m = np.zeros((len(g), t_max), dtype=np.float32)
        for r, s in enumerate(g):
            n = lengths[s]
            x[r, :n] = xs[s]
            y[r, :n] = ys[s]
            m[r, :n] = 1.0
        batches.append((torch.from_numpy(x), torch.from_numpy(y), torch.from_numpy(m)))
        total_steps += len(g) * t_max
        padded_steps += len(g) * t_max - int(lengths[g].sum())

    torch.manual_seed(seed)
    lstm = torch.nn.LSTM(INPUT, hidden, num_layers=1, batch_first=True)
    head = torch.nn.Linear(hidden, OUTPUT)
    params = list(lstm.parameters()) + list(head.parameters())
    opt = torch.optim.Adam(params, lr=0.01)

    t0 = time.perf_counter()
    total_loss = 0.0
    for x, y, m in batches:
        opt.zero_grad(set_to_none=True)
        seq, _ = lstm(x)
        pred = head(seq)
        loss = ((pred - y) ** 2 * m.unsqueeze(-1)).sum() / (OUTPUT * m.sum())
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        total_loss += loss.item()
    seconds = time.perf_counter() - t0
    assert np.isfinite(total_loss)
    return {
        "bench": "lstm_epoch",
        "threads": threads,
        "sequences": sequences,
        "batch": batch,
        "hidden": hidden,
        "seconds": round(seconds, 3),
        "padding_fraction": round(padded_steps / total_steps, 5),
        "steps": int(lengths.sum()),
        "data": data or "synthetic",
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--hidden", type=int, default=350)
    ap.add_argument("--sequences", type=int, default=5000)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--data", default="", help="an `evcatch dataset` CSV (e.g. DIR/train/events.csv) instead of synthetic sequences")
    ap.add_argument("--omp-passive", action="store_true", help="OMP_WAIT_POLICY=PASSIVE (see above)")
    only = ap.add_mutually_exclusive_group()
    only.add_argument("--step-only", action="store_true")
    only.add_argument("--epoch-only", action="store_true")
    a = ap.parse_args()

    torch.set_num_threads(a.threads)
    try:
        torch.set_num_interop_threads(a.threads)
    except RuntimeError:
        pass
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, "
          f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', '(unset)')}", file=sys.stderr)
    if not a.epoch_only:
        print(json.dumps(bench_step(a.threads, a.hidden, seed=a.seed)), flush=True)
    if not a.step_only:
        print(json.dumps(bench_epoch(a.threads, a.sequences, a.batch, a.hidden, seed=a.seed, data=a.data)), flush=True)


if __name__ == "__main__":
    main()
