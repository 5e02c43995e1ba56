"""What every `*-statistics` check shares: the policies asked for, checked; each policy's
episodes in both engines, split over two processes; our engine's episode through `learner
trajectory`."""

import json
import os
import subprocess
import tempfile
from concurrent.futures import ProcessPoolExecutor


def chosen_policies(requested, known):
    """The policies `--policies` names (every one of `known` where it names none); an unknown one
    ends the check with the known ones named."""
    policies = requested or list(known)
    unknown = [p for p in policies if p not in known]
    if unknown:
        raise SystemExit(f"unknown policies {unknown}: expected some of {list(known)}")
    return policies


def both_engines(episodes, policies, initial_states, pybullet_episodes, our_episodes):
    """Episodes 0 .. `episodes` − 1 of every policy in both engines, the episodes split over two
    processes. `initial_states(n)` gives the starts PyBullet's resets draw, which ours replays;
    `pybullet_episodes(policy, chunk)` and `our_episodes(policy, chunk, states)` return
    `(episode, record)` pairs. They run in other processes, so each is a module-level function or
    a `functools.partial` of one. Returns `{(engine, policy): [record, ...]}` in episode order."""
    chunks = [list(range(episodes))[k::2] for k in range(2)]
    with ProcessPoolExecutor(max_workers=2) as pool:
        states = pool.submit(initial_states, episodes).result()
        jobs = []
        for policy in policies:
            for chunk in chunks:
                jobs.append(("PyBullet", policy, pool.submit(pybullet_episodes, policy, chunk)))
                jobs.append(("ours", policy, pool.submit(our_episodes, policy, chunk, states)))
        results = {}
        for engine, policy, job in jobs:
            results.setdefault((engine, policy), []).extend(job.result())
    return {key: [record for _, record in sorted(pairs, key=lambda pair: pair[0])]
            for key, pairs in results.items()}


def trajectory(learner, env_name, state, actions, extra=()):
    """Our engine's episode: `learner trajectory --env ENV --state STATE` under `actions` (one row
    of numbers per step), one dict per step (the JSON lines after its header)."""
    fd, path = tempfile.mkstemp(suffix=".txt")
    try:
        with os.fdopen(fd, "w") as f:
            for a in actions:
                f.write(",".join(repr(float(v)) for v in a) + "\n")
        text = subprocess.run(
            [learner, "trajectory", "--env", env_name, "--state", state, "--actions", path]
            + list(extra),
            check=True, capture_output=True, text=True,
        ).stdout
    finally:
        os.unlink(path)
    return [json.loads(line) for line in text.splitlines()[1:]]
