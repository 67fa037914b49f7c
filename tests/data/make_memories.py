"""Write the fixture of controller memories saved by an older checkout (tests/test_memory.py reads it).

For a few missions: the world and every controller's memory at a cycle where the rules hold
state (avoiding, searching locally, a posterior detour, the flee planner's passes), the next
cycles' decisions, and the memories after them.  tests/data/memories-6de1fba.json was written by
the code of commit 6de1fba, before the memories were declared field by field::

    git worktree add /tmp/old 6de1fba && cd /tmp/old && PYTHONPATH=$PWD python \
        <this checkout>/tests/data/make_memories.py <this checkout>/tests/data/memories-6de1fba.json

The controllers fly the default policies, so the old checkout must hold this checkout's shipped
weights: the file was last written with today's checkpoints/reach3d.pt (the DAgger imitation) copied
into the 6de1fba tree (``cp checkpoints/reach3d.* /tmp/old/checkpoints/``); every other case came out
byte for byte as before.
"""
import json
import sys

from hybridnav.agents import make_controllers
from hybridnav.config import load_scenario
from hybridnav.mission import play_cycle
from hybridnav.world import new_world

CASES = [  # scenario, controller kind, seed, wanted: a predicate on the memories that says "save here"
    ("reach2d-obstacles", "hybrid", 1_000_003, lambda ms: any(m["avoider"]["active"] for m in ms)),
    ("reach3d-obstacles-8", "hybrid", 1_000_001, lambda ms: any(m["avoider"]["active"] for m in ms)),
    ("search2d-obstacles-groups-1", "hybrid", 1_000_002,
     lambda ms: any(m["mode"] == "local" and m["avoider"]["active"] for m in ms)),
    ("search2d-groups-3", "hybrid", 1_005_009, lambda ms: all(m["team"] is not None for m in ms)
     and any(m["detour"][0] > 0 for m in ms)),
    ("search2d-moving-groups-3", "hybrid", 1_000_000, lambda ms: any(m["flee"] and m["flee"]["tasks"] for m in ms)),
    ("search2d-moving-groups-1", "hybrid", 1_000_004, lambda ms: any(m["mode"] == "local" for m in ms)),
    ("search2d-groups-3", "sweep", 1_000_000, lambda ms: True),   # any: the sweep's plan, leg and reach
]
NEXT = 15

out = []
for name, kind, first, wanted in CASES:
    cfg = load_scenario(name)
    for seed in range(first, first + 30):   # the first seed whose mission reaches the wanted state
        w = new_world(cfg, seed)
        ctrls = make_controllers(cfg, kind)
        hit = False
        for cycle in range(3000):
            ms = [c.state_dict() for c in ctrls]
            if cycle >= 5 and wanted(ms):
                hit = True
                break
            if w.done()[0]:
                break
            play_cycle(w, ctrls)
        if hit:
            break
    else:
        sys.exit(f"{name}: no wanted state")
    case = {"scenario": name, "controller": kind, "seed": seed, "cycle": int(w.cycle[0]),
            "world": w.to_dict(), "memories": [c.state_dict() for c in ctrls]}
    steps = []
    for _ in range(NEXT):
        if w.done()[0]:
            break
        r = play_cycle(w, ctrls)
        steps.append({str(n): d.to_dict() for n, d in r.decisions.items()})
    case["decisions"] = steps
    case["memories_after"] = [c.state_dict() for c in ctrls]
    case["pos_after"] = w.pos.tolist()
    out.append(json.loads(json.dumps(case)))
    print(name, kind, "saved at cycle", case["cycle"], file=sys.stderr)
json.dump({"revision": "6de1fba", "cases": out}, open(sys.argv[1], "w"), separators=(",", ":"))
