# Two commands are enough on a fresh machine: `make demo` and `make test`.
# Everything else (venv, packages, chromium for the browser tests) is set up on demand.

PY      ?= python3.11
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
# The hybridnav command and training's Python API set glibc's malloc themselves (hybridnav/allocator.py: memory
# freed is kept for reuse, two arenas), so `make train` and a plain `hybridnav train` run at the same speed.  The
# same settings stay exported here for the targets that run other Python processes -- pytest and the benchmark
# scripts -- whose timings (the suite's ~20 minutes) and memory bounds (the soak's) were measured with them.
test bench soak: export MALLOC_MMAP_THRESHOLD_ ?= 2000000000
test bench soak: export MALLOC_TRIM_THRESHOLD_ ?= 4000000000
test bench soak: export MALLOC_ARENA_MAX ?= 2

.PHONY: setup demo run test lint bench soak train plans eval results clean chromium

setup: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	# The CPU build of torch lies on disk; an unpinned torch would pull a multi-GB CUDA build.
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e '.[dev,ray]'
	@touch $(STAMP)

demo: setup
	$(BIN)/hybridnav serve --scenario reach2d-obstacles

run: setup
	$(BIN)/hybridnav run reach2d-obstacles --seed 0

chromium:
	@command -v chromium >/dev/null 2>&1 || { apt-get update && apt-get install -y --no-install-recommends chromium; }

lint: setup
	$(BIN)/ruff check hybridnav webui tests benchmarks
	$(BIN)/mypy

test: setup chromium lint
	# The slowest tests are listed at the end, to keep the suite within its ~20 minutes on 2 cores.
	$(BIN)/python -m pytest -q --durations=25

bench: setup
	-$(BIN)/python -m pip install -q dsse
	$(BIN)/python benchmarks/env_throughput.py

soak: setup
	$(BIN)/python benchmarks/soak.py --minutes 30 --clients 5 --churn-every 60

# Each model is 15-25 minutes on one quiet core; training writes beside the shipped file's name.  Each card
# names the code's revision, "+dirty" only for changes outside checkpoints/ (the lines before rewrote tracked
# files there), and pins by SHA-256 what it read there (search-local's warm start: inputs).
train: setup
	# reach2d (no obstacles): the oracle imitation with the mask, no PPO.  It replaced a PPO file (1e6 steps) whose
	# card was +dirty; greedy equals the oracle there, so the bar is non-inferiority (README).
	$(BIN)/hybridnav train reach2d --warm-start oracle --action-mask --imitation-rounds 10 --imitation-worlds 32 \
		--steps 0 --eval-episodes 200 --out checkpoints/reach2d.pt
	# Imitation of the oracle (DAgger with soft labels, 10 rounds, the action mask built in), then PPO kickstarted by
	# a decaying teacher-KL term.  The shipped file is this command's, stopped by hand after its 50k-step evaluation
	# (held-out success 88.0 % against the imitation's 89.5 %): it holds the imitation's weights, kept at 0 PPO steps.
	$(BIN)/hybridnav train reach2d-obstacles --warm-start oracle --action-mask --imitation-rounds 10 \
		--imitation-worlds 32 --steps 200000 --teacher-kl 1.0 --teacher-kl-steps 200000 --eval-every 50000 \
		--eval-episodes 200 --out checkpoints/reach2d-obstacles.pt
	# The paper-view 3D role (3 levels, the paper's rows): the same DAgger over the five obstacle counts as
	# reach3d-detour.pt, in the paper's view.  It replaced a PPO policy trained on 4 obstacles alone (1e6 steps),
	# which lost to greedy on every 3D row of docs/learning.md; this one beats greedy alone on 200 development
	# episodes per row (README).  The mask is not exact here: a vertical move passes an altitude no level shows.
	$(BIN)/hybridnav train reach3d-obstacles-4 \
		--mix reach3d-obstacles-8,reach3d-obstacles-12,reach3d-obstacles-16,reach3d-obstacles-20 --steps 0 \
		--warm-start oracle --action-mask --imitation-rounds 10 --imitation-worlds 40 --eval-episodes 100 \
		--out checkpoints/reach3d.pt
	# One 3D policy for 4-20 obstacles with the detour view (every altitude a vertical move passes is a level, so
	# the mask is exact): DAgger over the five obstacle counts at once; the default of the reach3d-detour-obstacles-N
	# rows (the paper rows keep the paper's view, which this file does not fit).
	$(BIN)/hybridnav train reach3d-obstacles-4 --set obs_levels=5 --set obs_level_step=1 \
		--mix reach3d-obstacles-8,reach3d-obstacles-12,reach3d-obstacles-16,reach3d-obstacles-20 --steps 0 \
		--warm-start oracle --action-mask --imitation-rounds 10 --imitation-worlds 40 --eval-episodes 100 \
		--out checkpoints/reach3d-detour.pt
	# The 2D detour view (obs_target_offset: two planes with the target's offset beyond the window, which the
	# Manhattan map alone does not show): the same DAgger budget as reach2d-obstacles.pt (10 rounds x 32 worlds,
	# the action mask), no PPO, so the two files differ by the view alone.
	$(BIN)/hybridnav train reach2d-detour-obstacles --warm-start oracle --action-mask --imitation-rounds 10 \
		--imitation-worlds 32 --steps 0 --eval-episodes 200 --out checkpoints/reach2d-detour.pt
	# The search's local slot: waypoints at 1 cell per move (a training ground, not a paper row).
	$(BIN)/hybridnav train hybridnav/scenarios/training/search2d-local.toml --steps 300000 \
		--warm-start checkpoints/reach2d-obstacles.pt --out checkpoints/search-local.pt
	# The ablation rows of Tables 1 and 2 (each from scratch, on its own reward).
	$(BIN)/hybridnav train reach2d-obstacles-euclidean --steps 300000 --out checkpoints/reach2d-obstacles-euclidean.pt
	$(BIN)/hybridnav train reach2d-obstacles-no-penalty --steps 300000 --out checkpoints/reach2d-obstacles-no-penalty.pt
	$(BIN)/hybridnav train reach2d-reward-t --steps 300000 --out checkpoints/reach2d-reward-t.pt
	$(BIN)/hybridnav curves

# The search's tuned sweep plans (hybridnav.agents.plan_tuning), about 6.5 minutes per 1,000,000 moves on
# one core (measured: 379 s).  3 and 4 groups, the hardest rows, go on from their first plan at a lower temperature (one
# annealing run varies by ~2% with its seed).  The obstacle variants share these worlds' plan fields
# (fleeing targets fly the lanes).
PLAN := env OMP_NUM_THREADS=1 $(BIN)/hybridnav plan
PLANS := checkpoints/plans
plans: setup
	printf '%s\n' 1 2 3 | xargs -P 2 -I G $(PLAN) search2d-groups-G --moves 800000 --seed 0 \
		--out $(PLANS)/search2d-groups-G.json --quiet
	$(PLAN) search2d-groups-3 --moves 1000000 --seed 1 --start $(PLANS)/search2d-groups-3.json --temperature 0.3 \
		--out $(PLANS)/search2d-groups-3.json --quiet
	$(PLAN) search2d-groups-4 --moves 2000000 --seed 2 --out $(PLANS)/search2d-groups-4.json --quiet
	$(PLAN) search2d-groups-4 --moves 1000000 --seed 4 --start $(PLANS)/search2d-groups-4.json \
		--out $(PLANS)/search2d-groups-4.json --quiet
	$(PLAN) search2d-groups-4 --moves 1000000 --seed 6 --start $(PLANS)/search2d-groups-4.json --temperature 0.3 \
		--out $(PLANS)/search2d-groups-4.json --quiet

eval: setup
	$(BIN)/hybridnav eval reach2d-obstacles --episodes 200 --seed 100000

# docs/results.md (the paper's tables: two to three hours on 2 cores) and docs/learning.md (the checkpoints
# against the greedy policy: about 45 minutes). An interrupted run goes on where it stopped; runs made by
# other code are played again.
# On a Ray cluster: make results RAY=HEAD_IP:6379 (or RAY=auto); see README, Running on a cluster.
RAY ?=
results: setup
	$(BIN)/hybridnav eval --paper --resume $(if $(RAY),--ray $(RAY))
	$(BIN)/hybridnav eval --learning --resume $(if $(RAY),--ray $(RAY))

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache reports
