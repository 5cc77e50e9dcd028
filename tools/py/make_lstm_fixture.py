#!/usr/bin/env python3
"""PyTorch reference fixture for the Rust LSTM (services/predictor/src/lstm).

Usage (from the repository root):
    python3 tools/py/make_lstm_fixture.py [OUT]
OUT defaults to services/predictor/tests/fixtures/lstm_small.safetensors.
Needs `pip install torch safetensors numpy` (written against torch 2.15.0 on CPU,
safetensors 0.8.0, numpy 2.4). The output is bit-for-bit the same on every run.

Model (PyTorch layout, gates in the order i, f, g, o):
    lstm = torch.nn.LSTM(input_size=3, hidden_size=5, num_layers=1, batch_first=True)
    head = torch.nn.Linear(5, 2), applied to h at every time step
    zero initial state, h0 = c0 = 0.
Data: B = 3 sequences padded to T = 7 steps, lengths [7, 4, 1];
    x [B, T, 3] ~ N(0, 1), 0 at padding;  y [B, T, 2] ~ N(0, 1), 0 at padding;
    mask [B, T] = 1 for t < length, else 0.
Loss (masked MSE, the mean over valid (step, output) pairs):
    loss = sum_{b, t, k} mask[b, t] * (pred[b, t, k] - y[b, t, k])^2 / (2 * sum_{b, t} mask[b, t])
Padding comes after the valid steps, so padded steps cannot influence the loss, the final
state or the gradients (checked below against packed sequences and a hand-written loop).

Determinism and precision: torch.manual_seed(0); the parameters are PyTorch's default
initialisation (drawn in float32, in the order LSTM, Linear) and x, y, the step case are drawn
in float32 after them, so every stored *input* is exactly the float32 value used. The
reference computation (forward, loss, backward) is then done in float64 from those values and
its results are rounded to float32. Every tensor in the file is float32, except `lengths`,
which is int64.

Tensors written (float32 unless said):
    lstm.weight_ih_l0 [20, 3], lstm.weight_hh_l0 [20, 5], lstm.bias_ih_l0 [20], lstm.bias_hh_l0 [20],
    head.weight [2, 5], head.bias [2],
    x [3, 7, 3], y [3, 7, 2], mask [3, 7], lengths [3] (int64),
    pred [3, 7, 2]        head output at every step (padding steps computed normally, x = 0 there),
    h_final, c_final [3, 5]  the state after step length-1 of each sequence,
    loss [1],
    grad.<parameter name> for each of the six parameters above (same shapes),
    step.h0, step.c0 [5], step.x [3]  (random, a single run-time step with the same weights),
    step.h1, step.c1 [5], step.out [2] = head(h1).
Metadata: {"torch_version", "description"}.
"""

import json
import os
import struct
import sys

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import save_file

INPUT, HIDDEN, OUTPUT = 3, 5, 2
LENGTHS = [7, 4, 1]
B, T = len(LENGTHS), max(LENGTHS)

DEFAULT_OUT = os.path.join(
    os.path.dirname(os.path.abspath(__file__)),
    "..", "..", "services", "predictor", "tests", "fixtures", "lstm_small.safetensors",
)


def masked_mse(pred: torch.Tensor, y: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """sum(mask * (pred - y)^2) / (outputs * valid steps)."""
    se = ((pred - y) ** 2 * mask.unsqueeze(-1)).sum()
    return se / (pred.shape[-1] * mask.sum())


def canonicalise_header(path: str) -> None:
    """Rewrites the safetensors header with the metadata keys in a fixed (sorted) order.

    safetensors keeps `__metadata__` in a hash map, so its key order (and so the file's bytes)
    changes from run to run; the tensor entries and the data are already in a fixed order.
    Data offsets are relative to the end of the header, so only the header changes."""
    with open(path, "rb") as f:
        raw = f.read()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8:8 + n].decode("utf-8"), object_pairs_hook=dict)
    meta = header.pop("__metadata__", None)
    out = {}
    if meta is not None:
        out["__metadata__"] = dict(sorted(meta.items()))
    out.update(header)
    text = json.dumps(out, separators=(",", ":"), ensure_ascii=False).encode("utf-8")
    text += b" " * (-len(text) % 8)  # safetensors pads the header with spaces to 8 bytes
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(text)) + text + raw[8 + n:])


def manual_forward(p: dict, x: torch.Tensor, h: torch.Tensor, c: torch.Tensor):
    """One LSTM step written out (gate order i, f, g, o); x [.., I], h, c [.., H]."""
    z = x @ p["weight_ih_l0"].T + p["bias_ih_l0"] + h @ p["weight_hh_l0"].T + p["bias_hh_l0"]
    zi, zf, zg, zo = z.chunk(4, dim=-1)
    i, f, g, o = torch.sigmoid(zi), torch.sigmoid(zf), torch.tanh(zg), torch.sigmoid(zo)
    c = f * c + i * g
    h = o * torch.tanh(c)
    return h, c


def main() -> None:
    out_path = os.path.normpath(sys.argv[1] if len(sys.argv) > 1 else DEFAULT_OUT)
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    torch.manual_seed(0)

    # Parameters: PyTorch's default init, drawn in float32.
    lstm = torch.nn.LSTM(input_size=INPUT, hidden_size=HIDDEN, num_layers=1, batch_first=True)
    head = torch.nn.Linear(HIDDEN, OUTPUT)

    # Data, float32, then zeroed at padding.
    lengths = torch.tensor(LENGTHS, dtype=torch.int64)
    mask32 = (torch.arange(T).unsqueeze(0) < lengths.unsqueeze(1)).to(torch.float32)  # [B, T]
    x32 = torch.randn(B, T, INPUT) * mask32.unsqueeze(-1)
    y32 = torch.randn(B, T, OUTPUT) * mask32.unsqueeze(-1)

    # Run-time step case.
    h0_32 = torch.randn(HIDDEN)
    c0_32 = torch.randn(HIDDEN)
    xs_32 = torch.randn(INPUT)

    # Reference computation in float64 from the exact float32 values.
    lstm = lstm.double()
    head = head.double()
    x, y, mask = x32.double(), y32.double(), mask32.double()

    seq, _ = lstm(x)  # zero initial state; runs through padding with x = 0
    pred = head(seq)  # [B, T, O]
    loss = masked_mse(pred, y, mask)
    params = {
        **{f"lstm.{n}": p for n, p in lstm.named_parameters()},
        **{f"head.{n}": p for n, p in head.named_parameters()},
    }
    grads = torch.autograd.grad(loss, list(params.values()))
    grads = dict(zip(params.keys(), grads))

    with torch.no_grad():
        # Final state at step length-1 of each sequence, from packed sequences.
        packed = torch.nn.utils.rnn.pack_padded_sequence(x, lengths, batch_first=True, enforce_sorted=False)
        _, (h_n, c_n) = lstm(packed)
        h_final, c_final = h_n[0], c_n[0]  # [B, H]

    # Cross-checks (float64): a hand-written loop over valid steps only, with its own loss and
    # gradients, must agree with the padded nn.LSTM run.
    p_ref = {n: p.detach().clone().requires_grad_(True) for n, p in lstm.named_parameters()}
    hw = head.weight.detach().clone().requires_grad_(True)
    hb = head.bias.detach().clone().requires_grad_(True)
    se = torch.zeros((), dtype=torch.float64)
    hs, cs = [], []
    for b in range(B):
        h = torch.zeros(HIDDEN, dtype=torch.float64)
        c = torch.zeros(HIDDEN, dtype=torch.float64)
        for t in range(LENGTHS[b]):
            h, c = manual_forward(p_ref, x[b, t], h, c)
            se = se + ((h @ hw.T + hb - y[b, t]) ** 2).sum()
        hs.append(h)
        cs.append(c)
    loss_ref = se / (OUTPUT * sum(LENGTHS))
    g_ref = torch.autograd.grad(loss_ref, [p_ref[n] for n in p_ref] + [hw, hb])
    g_ref = dict(zip(params.keys(), g_ref))
    tol = dict(rtol=1e-12, atol=1e-14)
    assert torch.allclose(loss, loss_ref, **tol), (loss, loss_ref)
    assert torch.allclose(h_final, torch.stack(hs), **tol)
    assert torch.allclose(c_final, torch.stack(cs), **tol)
    assert torch.allclose(h_final, seq[torch.arange(B), lengths - 1], **tol)
    for n in params:
        assert torch.allclose(grads[n], g_ref[n], **tol), n

    # The run-time step: LSTMCell sharing the weights.
    cell = torch.nn.LSTMCell(INPUT, HIDDEN).double()
    with torch.no_grad():
        cell.weight_ih.copy_(lstm.weight_ih_l0)
        cell.weight_hh.copy_(lstm.weight_hh_l0)
        cell.bias_ih.copy_(lstm.bias_ih_l0)
        cell.bias_hh.copy_(lstm.bias_hh_l0)
        h1, c1 = cell(xs_32.double().unsqueeze(0), (h0_32.double().unsqueeze(0), c0_32.double().unsqueeze(0)))
        h1, c1 = h1[0], c1[0]
        s_out = head(h1)
        h1m, c1m = manual_forward({n: p.detach() for n, p in lstm.named_parameters()},
                                  xs_32.double(), h0_32.double(), c0_32.double())
        assert torch.allclose(h1, h1m, **tol) and torch.allclose(c1, c1m, **tol)

    def f32(t: torch.Tensor) -> torch.Tensor:
        return t.detach().to(torch.float32).contiguous()

    tensors = {n: f32(p) for n, p in params.items()}
    tensors.update({
        "x": x32.contiguous(),
        "y": y32.contiguous(),
        "mask": mask32.contiguous(),
        "lengths": lengths.contiguous(),
        "pred": f32(pred),
        "h_final": f32(h_final),
        "c_final": f32(c_final),
        "loss": f32(loss.reshape(1)),
    })
    tensors.update({f"grad.{n}": f32(g) for n, g in grads.items()})
    tensors.update({
        "step.h0": h0_32.contiguous(),
        "step.c0": c0_32.contiguous(),
        "step.x": xs_32.contiguous(),
        "step.h1": f32(h1),
        "step.c1": f32(c1),
        "step.out": f32(s_out),
    })
    # Stored float32 inputs must be the exact values the float64 reference used.
    for n in params:
        assert torch.equal(tensors[n].double(), params[n].detach()), n

    metadata = {
        "torch_version": torch.__version__,
        "description": (
            "evcatch LSTM reference: nn.LSTM(3, 5, batch_first=True) + nn.Linear(5, 2) at every step, "
            "gates i,f,g,o, h0=c0=0; B=3, T=7, lengths [7,4,1], x/y zero at padding; "
            "loss = sum(mask*(pred-y)^2) / (2*sum(mask)); torch.manual_seed(0); inputs drawn in "
            "float32, reference computed in float64, all tensors float32 except lengths (int64); "
            "step.* = one LSTMCell step from (step.h0, step.c0) on step.x with the same weights, "
            "step.out = head(step.h1). Made by tools/py/make_lstm_fixture.py."
        ),
    }
    os.makedirs(os.path.dirname(out_path), exist_ok=True)
    save_file(tensors, out_path, metadata=metadata)
    canonicalise_header(out_path)
    # Read back: every tensor and the metadata must survive the header rewrite.
    with safe_open(out_path, framework="pt") as f:
        assert f.metadata() == metadata
        assert sorted(f.keys()) == sorted(tensors)
        for n, t in tensors.items():
            assert torch.equal(f.get_tensor(n), t), n

    print(f"wrote {out_path} ({os.path.getsize(out_path)} bytes, torch {torch.__version__})")
    for n, t in tensors.items():
        print(f"  {n:22s} {str(t.dtype).replace('torch.', ''):8s} {list(t.shape)}")
    print(f"loss = {loss.item():.17g} (float64), stored float32 {tensors['loss'].item():.9g}")
    print(f"h_final[0] = {np.array2string(tensors['h_final'][0].numpy(), precision=6)}")
    print(f"step.out = {np.array2string(tensors['step.out'].numpy(), precision=6)}")


if __name__ == "__main__":
    main()
