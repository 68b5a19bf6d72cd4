"""The study as a Ray task graph (README, "Running a study on a cluster").

    python -m zlik.study --preset quick --seeds 3 --datasets /shared/datasets \\
        --runs /shared/runs [--address auto|ray://HOST:PORT]

The stages, their order and each stage's command come from the CLI
(``zlik reproduce … --stages --json``): this file holds no copy of the pipeline. Each
stage becomes one Ray task that runs ``zlik reproduce … --stage ID`` on a worker, once
the stages it waits for are done. Every flag this driver does not know is passed to
``zlik reproduce`` unchanged, so the study is the one ``zlik reproduce`` with the same
flags would run, and its ``results.json`` is the same, bit for bit.

Datasets and runs must live on a path every node sees (a shared filesystem); a stage
decides from those files whether it is done, and a training stage resumes from its
checkpoint, so a task Ray retries after its worker died goes on where it stopped.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from typing import Callable, Dict, List, Optional

__all__ = ["stage_graph", "run_study", "main"]


def zlik_binary(given: Optional[str] = None) -> str:
    """``--zlik``, else ``$ZLIK_BIN``, else ``zlik`` on PATH; made absolute for the workers."""
    path = given or os.environ.get("ZLIK_BIN") or shutil.which("zlik")
    if not path or not os.path.isfile(path):
        raise SystemExit(
            "no zlik binary: pass --zlik PATH (on storage every node sees), set ZLIK_BIN, "
            "or put zlik on PATH (cargo build --release --bin zlik)"
        )
    return os.path.abspath(path)


def stage_graph(zlik: str, reproduce_args: List[str]) -> dict:
    """``zlik reproduce ARGS --stages --json``: the study folder and every stage with the
    stages it waits for, what it needs (``device`` or ``cpu``) and its command."""
    cmd = [zlik, "reproduce", *reproduce_args, "--stages", "--json"]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{p.stderr.strip()}")
    return json.loads(p.stdout)


def _die_with_parent() -> None:
    # The stage's process dies with the worker that started it (Linux), so a killed
    # worker's trainer releases its run folder's lock before Ray retries the task.
    PR_SET_PDEATHSIG = 1
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


def _tail(path: str, lines: int = 20) -> str:
    try:
        with open(path, "rb") as f:
            text = f.read()[-16384:].decode("utf-8", "replace")
    except OSError:
        return "(no log)"
    return "\n".join(text.splitlines()[-lines:])


def log_path(study: str, stage_id: str) -> str:
    return os.path.join(study, "logs", stage_id.replace("/", "-") + ".log")


def run_one(zlik: str, node: dict, study: str, threads: int, env: Dict[str, str]) -> dict:
    """One stage in a subprocess, its output appended to its log (a retried attempt keeps
    the earlier one's). The thread count is the task's CPUs; results do not depend on it."""
    log = log_path(study, node["id"])
    os.makedirs(os.path.dirname(log), exist_ok=True)
    full_env = dict(os.environ, **env, RAYON_NUM_THREADS=str(threads))
    # A GPU task: Ray names the GPU(s) it granted; the trainer opens that one.
    try:
        import ray

        gpus = ray.get_gpu_ids()
        if gpus:
            full_env["ZLIK_GPU"] = str(int(gpus[0]))
    except Exception:  # noqa: BLE001 - not inside Ray (tests call run_one directly)
        pass
    t = time.time()
    with open(log, "ab") as f:
        f.write(f"\n# {time.strftime('%Y-%m-%d %H:%M:%S')} pid {os.getpid()}: {' '.join(node['argv'])}\n".encode())
        f.flush()
        rc = subprocess.call(
            [zlik, *node["argv"]], stdout=f, stderr=subprocess.STDOUT, env=full_env, preexec_fn=_die_with_parent
        )
    out = {"id": node["id"], "seconds": time.time() - t, "returncode": rc, "log": log, "threads": threads}
    if rc != 0:
        out["tail"] = _tail(log)
    else:
        last = _tail(log, 1).split()
        out["status"] = last[-1] if last and last[-1] in ("ran", "skipped") else "ran"
    return out


class StageFailed(SystemExit):
    """A stage that failed for good: its name, command and the tail of its log."""

    def __init__(self, result: dict, zlik: str, node: dict):
        self.result = result
        cmd = " ".join([zlik, *node["argv"]])
        super().__init__(
            f"stage {node['id']} failed (exit {result['returncode']}); the study stops here.\n"
            f"command: {cmd}\nlog: {result['log']}\n--- last lines ---\n{result['tail']}"
        )


def run_study(
    graph: dict,
    zlik: str,
    cpus_per_task: int = 1,
    gpus_per_task: float = 1.0,
    env: Optional[Dict[str, str]] = None,
    echo: Callable[[str], None] = print,
) -> List[dict]:
    """Submit every stage of ``graph`` to the Ray cluster ``ray.init`` connected to, each
    once the stages it waits for are done; returns each stage's result in finishing
    order. A failed stage cancels the running ones and raises :class:`StageFailed`."""
    import ray

    gpus_there = ray.cluster_resources().get("GPU", 0) >= gpus_per_task > 0
    # max_retries: a worker that died (killed, out of memory, node lost) is retried;
    # a stage that exits with an error is not (it would fail the same way again).
    task = ray.remote(max_retries=3)(run_one)
    nodes = {n["id"]: n for n in graph["stages"]}
    done: set = set()
    running: Dict[object, dict] = {}
    results: List[dict] = []
    study = graph["study"]

    # A stage that is ready while nothing else runs stays alone until it ends (nothing can
    # become ready meanwhile), so it gets one whole node: eval and drive at the end, and
    # generate and embed at the start, would otherwise idle all but cpus_per_task cores.
    # Results do not depend on the thread count.
    node_cpus = max([int(n["Resources"].get("CPU", 0)) for n in ray.nodes() if n.get("Alive")] + [cpus_per_task])

    def submit_ready() -> None:
        queued = done | {r["id"] for r in running.values()}
        ready = [n for n in graph["stages"] if n["id"] not in queued and all(a in done for a in n["after"])]
        for n in ready:
            cpus = node_cpus if len(ready) == 1 and not running else cpus_per_task
            opts = {"num_cpus": cpus}
            if n["needs"] == "device" and gpus_there:
                opts["num_gpus"] = gpus_per_task
            ref = task.options(**opts, name=n["id"]).remote(zlik, n, study, cpus, env or {})
            running[ref] = n

    submit_ready()
    while running:
        ready, _ = ray.wait(list(running), num_returns=1)
        node = running.pop(ready[0])
        try:
            r = ray.get(ready[0])
        except ray.exceptions.RayError as e:  # the worker kept dying, or Ray could not run the task
            what = "its worker died on every try" if isinstance(e, ray.exceptions.WorkerCrashedError) else type(e).__name__
            r = {"returncode": f"none: {what}", "log": log_path(study, node["id"])}
            r["tail"] = f"{_tail(r['log'])}\n--- Ray ---\n{e}"
        if r["returncode"] != 0:
            for ref in running:
                ray.cancel(ref, force=True)
            raise StageFailed(r, zlik, node)
        done.add(node["id"])
        results.append(r)
        echo(f"== {node['id']}: {r['status']} ({r['seconds']:.1f} s, {r['threads']} threads)")
        submit_ready()
    missing = set(nodes) - done
    if missing:
        raise SystemExit(f"stages never became ready (a cycle?): {', '.join(sorted(missing))}")
    return results


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m zlik.study",
        description="Run `zlik reproduce`'s study as a Ray task graph. Flags it does not know "
        "(--preset, --seeds, --datasets, --runs, --max-steps, --device, …) go to `zlik reproduce`.",
    )
    ap.add_argument("--address", help="Ray cluster: auto (the one `ray start` made), ray://HOST:PORT; default: a local Ray")
    ap.add_argument("--zlik", help="the zlik binary (default: $ZLIK_BIN, else zlik on PATH)")
    ap.add_argument("--cpus-per-task", type=int, default=1, help="CPUs (and threads) per stage (default 1)")
    ap.add_argument("--gpus-per-task", type=float, default=1.0, help="GPUs per device stage when the cluster has GPUs (default 1)")
    ap.add_argument("--num-cpus", type=int, help="CPUs of the local Ray started without --address")
    ours, reproduce_args = ap.parse_known_args(argv)
    if ours.cpus_per_task < 1:
        ap.error("--cpus-per-task must be at least 1")
    zlik = zlik_binary(ours.zlik)
    graph = stage_graph(zlik, reproduce_args)
    import ray

    t = time.time()
    if ours.address:
        ray.init(address=ours.address, log_to_driver=False)
    else:
        ray.init(num_cpus=ours.num_cpus, log_to_driver=False, include_dashboard=False)
    echo = lambda line: print(line, flush=True)  # noqa: E731
    echo(f"study {graph['study']}: {len(graph['stages'])} stages on {ray.cluster_resources()}")
    # Workers were started by the cluster, not by us: the driver's ZLIK_* settings (device,
    # limits, validation, log level) reach every stage explicitly. ZLIK_GPU is per task.
    env = {k: v for k, v in os.environ.items() if (k.startswith("ZLIK_") and k != "ZLIK_GPU") or k == "RUST_LOG"}
    try:
        run_study(graph, zlik, ours.cpus_per_task, ours.gpus_per_task, env=env, echo=echo)
    except StageFailed as e:
        print(e.code, file=sys.stderr)
        return 1
    finally:
        ray.shutdown()
    echo(f"total {time.time() - t:.1f} s")
    echo(f"report: {graph['report']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
