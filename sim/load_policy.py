"""Load a policy that `crossinstruct refine` (or a refinement job) wrote as safetensors, with NumPy
only, and act with it:

    from load_policy import load_policy
    act = load_policy("refine-out/policy.safetensors")
    action = act(state)              # state: the refinement's state vector (see below)

The file holds the actor's layers `actor.{i}.weight` (in × out) and `actor.{i}.bias`, ReLU between
layers and tanh on the output, and the state normalisation `state_mean`, `state_std`. What the
state is depends on the run's conditioning (its report's `conditioning`, server/refine/src/refine.rs):
- `state`: Meta-World's 39-number observation alone; the output is the action `[dx, dy, dz, grip]`
  in [-1, 1]^4 itself, to step the environment with (no plan needed).
- `residual`: the observation followed by the tracked plan waypoint (xyz), its gripper state
  (0 open, 1 closed) and the fraction of the plan done (44 numbers); the output is a residual
  that is added to the plan's own tracking action and clipped.

    python3 load_policy.py policy.safetensors 0.1 0.2 ...   # prints the action for one state
"""
from __future__ import annotations

import json
import struct
import sys

import numpy as np

_DTYPES = {"F32": np.float32, "F64": np.float64, "F16": np.float16}


def read_safetensors(path: str) -> dict[str, np.ndarray]:
    with open(path, "rb") as f:
        data = f.read()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8:8 + n])
    body = data[8 + n:]
    out = {}
    for name, info in header.items():
        if name == "__metadata__":
            continue
        start, end = info["data_offsets"]
        out[name] = np.frombuffer(body[start:end], dtype=_DTYPES[info["dtype"]]).reshape(info["shape"])
    return out


def load_policy(path: str):
    t = read_safetensors(path)
    layers = []
    while f"actor.{len(layers)}.weight" in t:
        i = len(layers)
        layers.append((t[f"actor.{i}.weight"].astype(np.float32), t[f"actor.{i}.bias"].astype(np.float32)))
    mean, std = t["state_mean"].astype(np.float32), t["state_std"].astype(np.float32)

    def act(state) -> np.ndarray:
        h = (np.asarray(state, dtype=np.float32) - mean) / std
        for k, (w, b) in enumerate(layers):
            h = h @ w + b
            h = np.maximum(h, 0.0) if k + 1 < len(layers) else np.tanh(h)
        return h

    return act


if __name__ == "__main__":
    policy = load_policy(sys.argv[1])
    print(json.dumps([float(x) for x in policy([float(v) for v in sys.argv[2:]])]))
