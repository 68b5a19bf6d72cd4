#!/usr/bin/env python3
"""The paper study's wall time on N workers: the stage graph of `zlik reproduce --stages
--json` scheduled with measured stage times (README, "Running a study on a cluster").

    python3 scripts/cluster_projection.py HOURS.json SEEDS N [N …]

HOURS.json maps a stage's last name (`pretrain`, `zlik`, `anycar-ft-20s`, `eval`, …) to its
hours on one worker (scripts/paper_cost.sh writes the training ones); stages it does not
name count as 0. Each worker runs one stage at a time; a ready stage goes to a free
worker, the one with the longest chain of stages after it first (list scheduling on the
critical path), as Ray would run the graph with one task per worker.
"""
import heapq
import json
import os
import subprocess
import sys


def graph(seeds):
    zlik = os.environ.get("ZLIK", "target/release/zlik")
    cmd = [zlik, "reproduce", "--preset", "paper", "--seeds", str(seeds), "--encoder", "-", "--stages", "--json"]
    return json.loads(subprocess.check_output(cmd))["stages"]


def makespan(stages, hours, workers):
    cost = {s["id"]: hours.get(s["id"].split("/")[-1], 0.0) for s in stages}
    after = {s["id"]: s["after"] for s in stages}
    later = {i: [s["id"] for s in stages if i in s["after"]] for i in cost}
    chain = {}
    for s in reversed(stages):  # the graph lists every stage after those it waits for
        chain[s["id"]] = cost[s["id"]] + max((chain[n] for n in later[s["id"]]), default=0.0)
    done, t, free = set(), 0.0, workers
    ready = [(-chain[i], i) for i in cost if not after[i]]
    heapq.heapify(ready)
    running = []  # (finish time, id)
    while ready or running:
        while ready and free:
            _, i = heapq.heappop(ready)
            heapq.heappush(running, (t + cost[i], i))
            free -= 1
        t, i = heapq.heappop(running)
        free += 1
        done.add(i)
        for n in later[i]:
            if all(a in done for a in after[n]):
                heapq.heappush(ready, (-chain[n], n))
    return t, max(chain.values())


def main():
    hours = json.load(open(sys.argv[1]))
    seeds = int(sys.argv[2])
    stages = graph(seeds)
    serial = sum(hours.get(s["id"].split("/")[-1], 0.0) for s in stages)
    print(f"paper study, {seeds} seed(s), {len(stages)} stages: {serial:.0f} h on one worker")
    for n in map(int, sys.argv[3:]):
        t, critical = makespan(stages, hours, n)
        print(f"{n:>3} workers: {t:7.1f} h  ({serial / t:4.1f}x; the longest chain alone is {critical:.1f} h)")


if __name__ == "__main__":
    main()
