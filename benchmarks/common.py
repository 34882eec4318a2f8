"""Shared by the benchmark scripts: print the results and write them to ``results/`` (not for --tiny runs)."""
import json
import os


def report(out: dict, path: str, write: bool) -> dict:
    print(json.dumps(out, indent=2, default=float))
    if write:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, "w") as f:
            json.dump(out, f, indent=2, default=float)
    return out
