"""Evaluation on a real Ray cluster of two nodes (hybridnav.cluster, ``hybridnav eval --ray``).

Ray registers its nodes under the machine's network address even when told 127.0.0.1, so the
cluster and its drivers run in a network namespace that has only loopback (``unshare -n``; the
tests run as root in CI).  One script (tests/ray_cluster_script.py) starts the cluster once for
the whole module, plays everything the tests look at and writes it to JSON: Ray's start-up is paid
once per test run, not per test.
"""

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hybridnav import cli
from hybridnav.evaluation import episode_seeds

pytest.importorskip("ray", reason="Ray is an extra: pip install -e '.[ray]' (make setup installs it)")

SCRIPT = Path(__file__).with_name("ray_cluster_script.py")
SCENARIO, EPISODES, SEED = "reach2d-obstacles", 6, 5


def _unshare_works() -> str | None:
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return "needs unshare and ip (util-linux, iproute2) for a loopback-only network namespace"
    p = subprocess.run(["unshare", "-n", "ip", "link", "set", "lo", "up"], capture_output=True, text=True)
    if p.returncode:
        return f"cannot make a network namespace (unshare -n: {p.stderr.strip()}); it needs root or CAP_SYS_ADMIN"
    return None


@pytest.fixture(scope="module")
def cluster_run(tmp_path_factory):
    why = _unshare_works()
    if why:
        pytest.skip(why)
    out = tmp_path_factory.mktemp("ray-cluster") / "result.json"
    t = time.perf_counter()
    p = subprocess.run(["unshare", "-n", "bash", "-c",
                        f'ip link set lo up && exec "{sys.executable}" "{SCRIPT}" "{out}"'],
                       capture_output=True, text=True, timeout=540)
    assert out.is_file(), f"the cluster script wrote nothing (rc {p.returncode}): {p.stderr[-3000:]}"
    result = json.loads(out.read_text())
    result["timings"]["fixture_s"] = round(time.perf_counter() - t, 1)
    print("ray cluster script timings:", result["timings"])
    assert p.returncode == 0, p.stderr[-3000:]
    return result


def _same_report(a, b):
    """Two reports of one run agree in every record and figure; only wall times and the Ray entry differ."""
    assert a["episodes"] == b["episodes"]  # every record, field by field
    assert [r["seed"] for r in a["episodes"]] == episode_seeds(SEED, EPISODES)
    for k in a["metrics"]:
        if k != "wall_seconds":
            assert a["metrics"][k] == b["metrics"][k], k
    for k in ("oracle", "paths_vs_oracle", "scenario", "controller", "seed", "world_seeds", "policy", "command"):
        assert a[k] == b[k], k


def test_the_cluster_has_two_nodes_on_loopback(cluster_run):
    assert cluster_run["nodes"] == ["127.0.0.1", "127.0.0.1"] and cluster_run["cpus"] == 2


def test_one_worker_two_workers_and_the_cluster_give_the_same_report(cluster_run):
    one, two, ray = (cluster_run[k] for k in ("workers1", "workers2", "cluster"))
    for run in (one, two, ray):
        assert run["rc"] == 0, run["stderr"]
    _same_report(one["report"], two["report"])
    _same_report(one["report"], ray["report"])
    assert one["report"]["oracle"]["episodes"] == EPISODES
    info = ray["report"]["ray"]
    # 6 episodes in chunks of 3, played on both nodes, none retried.
    assert info["chunks"] == 2 and info["chunk_episodes"] == 3 and info["nodes"] == 2 and info["retries"] == []
    assert "ray" not in one["report"] and "ray" not in two["report"]


def test_a_worker_killed_mid_task_is_retried_and_changes_no_figure(cluster_run):
    killed = cluster_run["killed"]
    assert killed["rc"] == 0, killed["stderr"]
    assert killed["kill"].get("pid"), "no Ray worker was seen playing a chunk, so none was killed"
    rep = killed["report"]
    retries = rep["ray"]["retries"]
    assert len(retries) == 1 and retries[0]["error"] == "WorkerCrashedError" and retries[0]["attempt"] == 1
    assert "a Ray worker died playing seeds" in killed["stderr"]
    one = cluster_run["workers1"]["report"]
    assert rep["episodes"] == one["episodes"]  # none lost, none twice
    assert {k: v for k, v in rep["metrics"].items() if k != "wall_seconds"} == \
        {k: v for k, v in one["metrics"].items() if k != "wall_seconds"}


def test_paper_on_the_cluster_writes_the_local_tables_and_resumes_from_chunks(cluster_run):
    paper = cluster_run["paper"]
    table = lambda text: [ln for ln in text.splitlines() if ln.startswith("| ")]  # noqa: E731
    assert table(paper["ray"]) and table(paper["ray"]) == table(paper["local"])
    assert "played as Ray tasks" in paper["ray"]
    # The interrupted run left 4 of its 6 episodes in chunks: only the third chunk was played.
    after = paper["after_resume"]
    assert after["ray"]["resumed_episodes"] == 4 and after["ray"]["chunks"] == 1
    assert after["episodes"] == paper["first"]["episodes"]
    assert table(paper["resumed"]) == table(paper["local"])
    assert "1 of 2 runs read back by `--resume`" in paper["resumed"]
    assert not paper["chunks_left"]  # a finished run's chunks are removed


@pytest.mark.parametrize("address,message", [
    ("127.0.0.1:9", "no Ray cluster answers there"),
    ("nonsense", "the Ray address must be HOST:PORT"),
])
def test_an_unreachable_cluster_is_one_line_and_exit_2(address, message, capsys, tmp_path):
    rc = cli.main(["eval", SCENARIO, "--episodes", "1", "--quiet", "--ray", address, "--reports", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())


def test_chunk_needs_ray(capsys, tmp_path):
    rc = cli.main(["eval", SCENARIO, "--episodes", "1", "--quiet", "--chunk", "2", "--reports", str(tmp_path)])
    assert rc == 2 and "--chunk goes with --ray" in capsys.readouterr().err


def test_a_sweep_trains_its_trials_as_ray_tasks_and_writes_their_files_here(cluster_run):
    sw = cluster_run["sweep"]
    assert sw["retries"] == [0, 0]
    for out, card in zip(sw["outs"], sw["cards"]):
        name = out.rsplit("/", 1)[-1]
        assert name in sw["files"] and name.replace(".pt", ".json") in sw["files"]
        assert name.replace(".pt", ".curve.csv") in sw["files"]
        # The card says where the weights are kept, not the node's temporary folder.
        assert card["training"]["out"] == out and card["steps"] == 128 and card["seed"] in (0, 1)
    assert [c["seed"] for c in sw["cards"]] == [0, 1]
    row = [ln for ln in sw["summary"].splitlines() if ln.startswith("| reach2d |")]
    assert len(row) == 1 and "| 0, 1 |" in row[0] and " ± " in row[0]
