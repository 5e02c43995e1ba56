#!/usr/bin/env python3
"""Compares two run directories: metrics.jsonl (all but wall times and pids) and every tensor of
checkpoint.safetensors, byte for byte. Standard library only. Exit 1 on any difference.

The checkpoint's resume state embeds the resolved config.toml. When the two runs' config.toml
differ (a commit added a setting), the lines that differ are printed and a differing resume
state is reported, not counted: everything that was trained (weights, normalizers, episode
snapshots) and every metric must still be identical."""
import json
import struct
import sys
from pathlib import Path

# Fields that measure wall time or name processes: they differ between any two runs.
UNTIMED = {"charts/sps", "system/collect_s", "system/update_s", "system/wall_s", "system/actor_pids"}


def metrics(run):
    lines = (run / "metrics.jsonl").read_text().splitlines()
    return [{k: v for k, v in json.loads(line).items() if k not in UNTIMED} for line in lines]


# Derived from every other tensor, which are compared one by one: files of earlier versions kept
# it as this tensor; later ones keep a SHA-256 in __metadata__, which is left out too.
CHECKSUM = "checksum.fnv1a64"


def tensors(run):
    """name -> (dtype, shape, bytes) of a safetensors file, its checksum left out."""
    data = (run / "checkpoint.safetensors").read_bytes()
    (header_len,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + header_len])
    body = data[8 + header_len :]
    return {
        name: (t["dtype"], tuple(t["shape"]), body[t["data_offsets"][0] : t["data_offsets"][1]])
        for name, t in header.items()
        if name not in ("__metadata__", CHECKSUM)
    }


def main(a, b):
    a, b = Path(a), Path(b)
    problems = []
    ma, mb = metrics(a), metrics(b)
    if len(ma) != len(mb):
        problems.append(f"metrics.jsonl: {len(ma)} vs {len(mb)} iterations")
    for i, (ra, rb) in enumerate(zip(ma, mb)):
        for key in sorted(set(ra) | set(rb)):
            if ra.get(key) != rb.get(key):
                problems.append(f"metrics.jsonl line {i + 1}: {key}: {ra.get(key)!r} vs {rb.get(key)!r}")
    ta, tb = tensors(a), tensors(b)
    ca, cb = ((run / "config.toml").read_text().splitlines() for run in (a, b))
    configs_differ = ca != cb
    if configs_differ:
        only_a = [line for line in ca if line not in cb]
        only_b = [line for line in cb if line not in ca]
        print(f"config.toml differs: only in the first {only_a}, only in the second {only_b}")
    for name in sorted(set(ta) | set(tb)):
        if ta.get(name) != tb.get(name):
            if name == "learner.resume_state" and configs_differ:
                print(f"checkpoint tensor {name} differs: it embeds the config.toml above")
                continue
            problems.append(f"checkpoint tensor {name} differs")
    for p in problems[:20]:
        print(p)
    label = f"{a.name} vs {b.name}: {len(ma)} iterations, {len(ta)} tensors"
    print(f"{label}: {'identical' if not problems else f'{len(problems)} differences'}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))
