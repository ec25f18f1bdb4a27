"""Independent readers for CrossInstruct's exports, used by the API tests.

Each subcommand reads files the way a user's own tools would (jsonschema, csv, PyYAML, NumPy)
and prints what it found as JSON on stdout, so the Rust test can check it. Run with Debian's
/usr/bin/python3 (python3-numpy, python3-yaml, python3-jsonschema).

    readers.py schema OPENAPI.json SCHEMA_NAME DOC.json   validate DOC against a component schema
    readers.py csv FILE.csv                                rows as dicts keyed by column name
    readers.py yaml FILE.yaml                              the YAML document as JSON
    readers.py npz FILE.npz PLAN_EXPORT.json               arrays, dtypes, shapes and statistics
"""

import csv
import json
import sys


def schema(openapi_path, name, doc_path):
    import jsonschema

    with open(openapi_path) as f:
        openapi = json.load(f)
    with open(doc_path) as f:
        doc = json.load(f)
    root = {"$ref": "#/components/schemas/" + name, "components": openapi["components"]}
    validator = jsonschema.Draft202012Validator(root)
    errors = [
        {"path": "/".join(str(p) for p in e.absolute_path), "message": e.message}
        for e in validator.iter_errors(doc)
    ]
    return {"valid": not errors, "errors": errors[:20]}


def read_csv(path):
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        return {"columns": reader.fieldnames, "rows": [
            {k: float(v) for k, v in row.items()} for row in reader
        ]}


def read_yaml(path):
    import yaml

    with open(path) as f:
        return yaml.safe_load(f)


def read_npz(path, plan_path):
    import numpy as np

    with open(plan_path) as f:
        plan = json.load(f)["plan"]
    mean = np.array([w["mean"] for w in plan["waypoints"]])  # (H, 3)
    h = mean.shape[0]
    data = np.load(path)  # allow_pickle defaults to False: plain arrays only
    arrays = {k: {"shape": list(data[k].shape), "dtype": str(data[k].dtype)} for k in data.files}
    obs = data["observations"]
    n = obs.shape[0] // h
    positions = obs[:, :3].astype(np.float64).reshape(n, h, 3)
    noise = positions - mean[None, :, :]
    # Roughness: mean squared second difference of the sample noise over its mean square. For
    # noise independent per step it is 6 (Var(a - 2b + c) = 6σ²); for squared-exponential
    # correlation of length scale l it is 6 - 8k(1) + 2k(2), k(d) = exp(-d²/2l²).
    second = noise[:, 2:, :] - 2 * noise[:, 1:-1, :] + noise[:, :-2, :]
    roughness = float(np.mean(np.sum(second**2, axis=2)) / np.mean(np.sum(noise**2, axis=2)))
    mean_error = positions.mean(axis=0) - mean
    starts = data["episode_starts"]
    ids = data["episode_ids"]
    actions = data["actions"].astype(np.float64)
    # Within an episode, obs[t] + action[t] (position part) is obs[t+1].
    follows = positions[:, :-1, :] + actions[:, :3].reshape(n, h, 3)[:, :-1, :]
    return {
        "arrays": arrays,
        "episodes": int(n),
        "horizon": int(h),
        "rms_mean_error_m": float(np.sqrt(np.mean(mean_error**2))),
        "mean_sigma_m": float(np.sqrt(np.mean(noise**2))),
        "roughness": roughness,
        "episode_starts_ok": bool(np.array_equal(starts, np.arange(n) * h)),
        "episode_ids_ok": bool(np.array_equal(ids, np.repeat(np.arange(n), h))),
        "terminals": int(data["terminals"].sum()),
        "terminal_at_ends": bool(np.all(data["terminals"].reshape(n, h)[:, -1])),
        "timeouts": int(data["timeouts"].sum()),
        "reward_sum": float(data["rewards"].sum()),
        "actions_chain_max_error_m": float(np.max(np.abs(follows - positions[:, 1:, :]))),
        "quaternion_norm_max_error": float(np.max(np.abs(np.linalg.norm(obs[:, 3:7], axis=1) - 1))),
    }


def main(argv):
    command = argv[1]
    if command == "schema":
        out = schema(argv[2], argv[3], argv[4])
    elif command == "csv":
        out = read_csv(argv[2])
    elif command == "yaml":
        out = read_yaml(argv[2])
    elif command == "npz":
        out = read_npz(argv[2], argv[3])
    else:
        raise SystemExit("unknown command " + command)
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main(sys.argv)
