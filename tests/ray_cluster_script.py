"""A real two-node Ray cluster on 127.0.0.1 and the evaluations tests/test_cluster.py checks.

Run inside a network namespace with only loopback (Ray registers nodes under the machine's network
address otherwise; see tests/test_cluster.py):

    unshare -n bash -c 'ip link set lo up; python tests/ray_cluster_script.py OUT.json'

It starts a head node and a second node (one CPU each, usage stats off), then plays, through the
``hybridnav eval`` command (its ``main``, in this process): one small evaluation with 1 local worker, with 2, by the
cluster's address, and by address again while one Ray worker is SIGKILLed in the middle of a
task; then a ``--paper`` of one scenario on the cluster (against the same locally), and its
``--resume`` from chunks an interrupted job left.  Everything it measured goes to OUT.json; the
nodes it started (and only those) are stopped at the end.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
SCENARIO, EPISODES, SEED = "reach2d-obstacles", 6, 5


SWEEP_TOML = """
out_dir = "{out}"
scenarios = ["reach2d"]
seeds = [0, 1]
[train]
steps = 128
n_worlds = 2
n_steps = 32
batch_size = 64
n_epochs = 1
eval_every = 128
eval_episodes = 2
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def descendants(roots: list[int]) -> list[int]:
    """Processes below ``roots`` (by parent links in /proc)."""
    parent: dict[int, int] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                fields = Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()
                parent[int(d)] = int(fields[1])
            except (OSError, IndexError, ValueError):
                continue
    out, frontier = [], set(roots)
    while frontier:
        kids = {p for p, pp in parent.items() if pp in frontier}
        out += sorted(kids)
        frontier = kids
    return out


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def hybridnav(*args: str, reports: Path) -> tuple[int, str]:
    """``hybridnav eval`` of the small run, in this process (one Ray job for all: its workers are
    reused); the exit status and what it wrote on stderr."""
    from hybridnav import cli

    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        rc = cli.main(["eval", SCENARIO, "--episodes", str(EPISODES), "--seed", str(SEED), "--quiet", "--json",
                       "--reports", str(reports), *args])
    return rc, err.getvalue()


def report(reports: Path) -> dict:
    return json.loads((reports / f"{SCENARIO}-hybrid-s{SEED}-n{EPISODES}.json").read_text())


def main(out_path: str) -> int:
    work = Path(out_path).parent
    sys.path.insert(0, str(REPO))
    # Token authentication off: the cluster is on loopback in its own namespace, and Ray 2.60 would
    # otherwise switch it on or off by whether ~/.ray/auth_token exists (a local ray.init makes one).
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0", RAY_AUTH_MODE="disabled", PYTHONPATH=str(REPO))
    os.environ.update(env)
    port = free_port()
    address = f"127.0.0.1:{port}"
    # Ray's unix sockets live under its temp dir, whose path must stay short (107 bytes).
    temp = Path(tempfile.mkdtemp(prefix="hnray-", dir="/tmp"))
    common = ["--num-cpus", "1", "--object-store-memory", str(80 * 2**20), "--disable-usage-stats", "--block"]
    nodes: list[subprocess.Popen] = []
    result: dict = {"address": address, "timings": {}}
    t0 = time.perf_counter()
    try:
        nodes.append(subprocess.Popen([str(BIN / "ray"), "start", "--head", "--port", str(port),
                                       "--node-ip-address", "127.0.0.1", "--include-dashboard=false",
                                       "--temp-dir", str(temp), *common], env=env, start_new_session=True,
                                      stdout=subprocess.DEVNULL, stderr=open(work / "head.log", "w")))
        import ray

        # Ray's start-up is mostly waiting (processes starting, registering with the head): the two local
        # evaluations, which need no Ray, are played meanwhile, the first while the head starts, the
        # second while the second node joins.
        def local_eval(name: str, workers: str) -> None:
            t = time.perf_counter()
            rc, err = hybridnav("--workers", workers, reports=work / name)
            result["timings"][name] = round(time.perf_counter() - t, 2)
            result[name] = {"rc": rc, "stderr": err[-2000:], "report": report(work / name) if rc == 0 else None}

        local_eval("workers1", "1")
        waited = time.perf_counter()
        deadline = time.time() + 60
        while True:
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=1):
                    break
            except OSError:
                if time.time() > deadline or nodes[0].poll() is not None:
                    raise RuntimeError("the head node did not start: see head.log") from None
                time.sleep(0.2)
        result["timings"]["head_wait_s"] = round(time.perf_counter() - waited, 2)
        nodes.append(subprocess.Popen([str(BIN / "ray"), "start", "--address", address,
                                       "--node-ip-address", "127.0.0.1", *common], env=env,
                                      start_new_session=True, stdout=subprocess.DEVNULL,
                                      stderr=open(work / "node2.log", "w")))
        local_eval("workers2", "2")
        waited = time.perf_counter()
        deadline = time.time() + 60
        ray.init(address=address, logging_level="ERROR", log_to_driver=False)
        while len([n for n in ray.nodes() if n["Alive"]]) < 2:
            if time.time() > deadline:
                raise RuntimeError("the second node did not join: see node2.log")
            time.sleep(0.2)
        result["nodes"] = [n["NodeManagerAddress"] for n in ray.nodes() if n["Alive"]]
        result["cpus"] = ray.cluster_resources().get("CPU")
        ray.shutdown()
        result["timings"]["join_wait_s"] = round(time.perf_counter() - waited, 2)
        result["timings"]["cluster_start_s"] = round(time.perf_counter() - t0, 2)

        # The same evaluation by the cluster's address (the two local ones are above).
        t = time.perf_counter()
        rc, err = hybridnav("--ray", address, "--chunk", "3", reports=work / "cluster")
        result["timings"]["cluster"] = round(time.perf_counter() - t, 2)
        result["cluster"] = {"rc": rc, "stderr": err[-2000:], "report": report(work / "cluster") if rc == 0 else None}

        # By address again, SIGKILLing the first Ray worker seen playing a chunk.
        killed: dict = {}

        def killer(stop: threading.Event) -> None:
            roots = [n.pid for n in nodes]
            while not stop.is_set():
                for pid in descendants(roots):
                    if cmdline(pid).startswith("ray::play_chunk"):
                        time.sleep(0.1)  # inside the task: one chunk of all 6 episodes, about 0.6 s on an idle machine
                        if cmdline(pid).startswith("ray::play_chunk"):
                            os.kill(pid, signal.SIGKILL)
                            killed.update(pid=pid, at_s=round(time.perf_counter() - t, 2))
                            return
                time.sleep(0.05)

        stop = threading.Event()
        th = threading.Thread(target=killer, args=(stop,), daemon=True)
        t = time.perf_counter()
        th.start()
        # One chunk of all the episodes: 3 took about 0.3 s on an idle machine, which the killer's 0.3 s wait missed.
        rc, err = hybridnav("--ray", address, "--chunk", str(EPISODES), "--no-oracle", reports=work / "killed")
        stop.set()
        th.join()
        result["timings"]["killed"] = round(time.perf_counter() - t, 2)
        result["killed"] = {"rc": rc, "stderr": err[-2000:], "kill": killed,
                            "report": report(work / "killed") if rc == 0 else None}

        # --paper of one scenario on the cluster and locally; then --resume from left chunks.
        from hybridnav import atomic
        from hybridnav import evaluation as ev

        ev.store.behaviour_key = lambda: "cluster-test"  # the checkout may hold uncommitted work
        names = ["reach2d"]
        t = time.perf_counter()
        ev.paper_report(episodes=6, seed=0, workers=1, out=work / "paper-local.md",
                        reports_dir=work / "paper-local", progress=False, names=names)
        ev.paper_report(episodes=6, seed=0, out=work / "paper-ray.md", reports_dir=work / "paper-ray",
                        progress=False, names=names, ray=address, chunk=2)
        first = json.loads((work / "paper-ray" / "paper" / "reach2d-learned-s0-n6.json").read_text())
        # As if the job had been killed with 2 of the run's 3 chunks written: report gone, chunks kept.
        (work / "paper-ray" / "paper" / "reach2d-learned-s0-n6.json").unlink()
        chunk_dir = work / "paper-ray" / "paper" / ".chunks" / "reach2d-learned-s0-n6"
        recs = first["episodes"]
        for part in (recs[0:2], recs[2:4]):
            atomic.write_text(chunk_dir / f"{part[0]['seed']}-{part[-1]['seed']}.json",
                                 json.dumps({"behaviour": first["behaviour"], "command": first["command"],
                                             "records": part}))
        ev.paper_report(episodes=6, seed=0, out=work / "paper-resumed.md", reports_dir=work / "paper-ray",
                        progress=False, names=names, ray=address, chunk=2, resume=True)
        resumed = json.loads((work / "paper-ray" / "paper" / "reach2d-learned-s0-n6.json").read_text())
        result["timings"]["paper"] = round(time.perf_counter() - t, 2)
        result["paper"] = {"local": (work / "paper-local.md").read_text(),
                           "ray": (work / "paper-ray.md").read_text(),
                           "resumed": (work / "paper-resumed.md").read_text(),
                           "first": first, "after_resume": resumed, "chunks_left": chunk_dir.exists()}

        # A training sweep of two tiny trials, one task each.
        from hybridnav import sweep

        (work / "sweep.toml").write_text(SWEEP_TOML.format(out=work / "sweep"))
        t = time.perf_counter()
        sw = sweep.load_sweep(work / "sweep.toml")
        trained = sweep.run_sweep(sw, ray=address, progress=False)
        summary = sweep.write_summary(sw, trained, "hybridnav train --sweep sweep.toml --ray ADDRESS")
        result["timings"]["sweep"] = round(time.perf_counter() - t, 2)
        result["sweep"] = {"summary": summary.read_text(), "files": sorted(f.name for f in (work / "sweep").iterdir()),
                           "outs": [r["trial"].out for r in trained], "retries": [r["retries"] for r in trained],
                           "cards": [json.loads(Path(r["trial"].out).with_suffix(".json").read_text())
                                     for r in trained]}
        from hybridnav import cluster

        cluster.disconnect()
    finally:
        # Stop what this script started, and only that: the nodes' process groups, then any
        # worker of theirs that left the group.
        below = descendants([n.pid for n in nodes])
        for n in nodes:
            try:
                os.killpg(n.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        # Up to 3 s for the nodes to stop by themselves (they usually take less), then SIGKILL.
        stop_by = time.monotonic() + 3
        while time.monotonic() < stop_by and any(n.poll() is None for n in nodes):
            time.sleep(0.1)
        for pid in [n.pid for n in nodes] + below:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        for n in nodes:
            n.wait(timeout=30)
        shutil.rmtree(temp, ignore_errors=True)
        result["timings"]["total_s"] = round(time.perf_counter() - t0, 2)
        Path(out_path).write_text(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
