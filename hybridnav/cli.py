"""The ``hybridnav`` command line (:data:`DESCRIPTION` is what ``--help`` says of it).

Each subcommand is a ``_cmd_<name>(args)`` function registered in :func:`build_parser`; heavy
imports happen inside them so ``hybridnav scenarios`` stays instant.  A
:class:`~hybridnav.errors.HybridnavError` anywhere is printed on one line and exits with 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

from hybridnav.errors import HybridnavError

#: the program's description in ``hybridnav --help`` (plain text: argparse prints it as it is)
DESCRIPTION = ("hybridnav: multi-drone navigation with a learned policy and expert rules, after the paper's "
               "hybrid navigator. Each subcommand has its own --help.")
GREEDY_HELP = ("fly the hand-written greedy policy in the learned slot (the baseline a checkpoint must beat) "
               "instead of the default policy")


def _check_policy_flags(args: argparse.Namespace) -> None:
    """--greedy and --checkpoint both fill the learned slot, which only hybrid and learned have."""
    if args.greedy and args.checkpoint:
        raise HybridnavError("give --greedy or --checkpoint, not both (each fills the learned slot)")
    if args.greedy and args.controller not in ("hybrid", "learned"):
        raise HybridnavError(f"--greedy fills the learned slot, which --controller {args.controller} does not "
                             "have: use it with --controller hybrid or learned")


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from hybridnav.config import load_scenario, scenario_names

    names = scenario_names()
    width = max(len(n) for n in names)
    for name in names:
        cfg = load_scenario(name)
        print(f"{name:<{width}}  {cfg.description}")
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from hybridnav.agents import Policy, greedy_policy, load_policy, make_controllers
    from hybridnav.config import load_scenario
    from hybridnav.mission import run_episode
    from hybridnav.world import new_world

    cfg = load_scenario(args.scenario)
    policy: Policy | None = None
    _check_policy_flags(args)
    if args.checkpoint:
        policy = load_policy(args.checkpoint, cfg)
    elif args.greedy:
        policy = greedy_policy(cfg)
    controllers = make_controllers(cfg, args.controller, policy=policy)
    world = new_world(cfg, args.seed)
    if args.video:
        result = _run_with_video(args, world, controllers)
    else:
        result = run_episode(world, controllers, seed=args.seed)
    print(f"{cfg.name} seed {args.seed} [{args.controller}] {result.summary()}")
    return 0


# ----- videos (hybridnav/video.py) -------------------------------------------------------------------

def _add_video_options(s: argparse.ArgumentParser, prefix: str, unit: str) -> None:
    s.add_argument(f"--{prefix}size", type=int, default=400, help="frame size in pixels (default 400)")
    s.add_argument(f"--{prefix}fps", type=int, default=10, help="frames per second of the video (default 10)")
    s.add_argument(f"--{prefix}every", type=int, default=1, help=f"a frame every N {unit}, and the last (default 1)")


def _run_with_video(args: argparse.Namespace, world, controllers):  # type: ignore[no-untyped-def]
    """``run --video``: the mission played as usual, a frame drawn after every cycle."""
    from tqdm import tqdm

    from hybridnav.mission import run_episode
    from hybridnav.render import FrameRenderer, check_size
    from hybridnav.video import MissionRecorder, VideoWriter

    _check_every(args.video_every, "--video-every")
    renderer = FrameRenderer(world.config, check_size(args.video_size, "--video-size"))
    most = world.config.max_cycles // args.video_every + 2
    writer = VideoWriter(args.video, args.video_fps, expected=(most, renderer.shape))   # refused before playing
    bar = tqdm(total=world.config.max_cycles, desc=f"video {args.video}", unit="cycle", file=sys.stderr,
               disable=args.quiet)
    try:
        with writer:
            rec = MissionRecorder(writer, renderer, every=args.video_every)
            rec.add(world)

            def on_cycle(cycle) -> None:  # type: ignore[no-untyped-def]
                rec.add(world, cycle.decisions)
                bar.update(1)

            result = run_episode(world, controllers, seed=args.seed, on_cycle=on_cycle)
            rec.finish()
    finally:
        bar.close()
    print(f"wrote {args.video}: {writer.frames} frames", file=sys.stderr)
    return result


def _check_every(value: int, flag: str) -> None:
    if value < 1:
        raise HybridnavError(f"{flag} must be an integer >= 1 (a frame every N cycles), got {value}")


def _cmd_video(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from hybridnav.render import FrameRenderer, check_size
    from hybridnav.video import VideoWriter, check_fps, history_pictures

    check_size(args.size, "--size")
    check_fps(args.fps)
    _check_every(args.every, "--every")
    with VideoWriter(args.out, args.fps) as writer:   # refuses an unwritable --out before reading
        pictures = history_pictures(args.state)          # refuses the whole file before drawing
        shown = pictures[::args.every]
        if shown[-1] is not pictures[-1]:
            shown.append(pictures[-1])
        renderer = FrameRenderer(pictures[0].config, args.size)
        writer.check_budget(len(shown), renderer.shape)
        for pic in tqdm(shown, desc=f"video {args.out}", unit="frame", file=sys.stderr, disable=args.quiet):
            writer.add(renderer.render(pic))
    print(f"{args.out}: {writer.frames} frames, cycles {pictures[0].cycle} to {pictures[-1].cycle}")
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    import json

    from hybridnav.training import TrainConfig, train

    if args.sweep:
        return _train_sweep(args)
    if args.ray:
        raise HybridnavError("--ray goes with --sweep (a single training runs here)")
    if not args.scenario or not args.out:
        raise HybridnavError("give a scenario and --out, or --sweep FILE.toml")

    tc = TrainConfig(scenario=args.scenario, out=args.out, steps=args.steps, n_worlds=args.worlds,
                     seed=args.seed, eval_every=args.eval_every, eval_episodes=args.eval_episodes,
                     resume=args.resume, near_border_frac=args.near_border_frac, warm_start=args.warm_start,
                     action_mask=args.action_mask, imitation_rounds=args.imitation_rounds,
                     imitation_worlds=args.imitation_worlds, teacher_kl=args.teacher_kl,
                     teacher_kl_steps=args.teacher_kl_steps,
                     mix_scenarios=[m for m in (args.mix or "").split(",") if m],
                     overrides=scenario_overrides(args.set or []))
    card = train(tc, progress=not args.quiet)
    ev = card.get("evaluation", {}).get("quick_eval", {})
    print(json.dumps({"checkpoint": args.out, "steps": card.get("steps"), "success_rate": ev.get("success_rate"),
                      "any_hit_rate": ev.get("any_hit_rate"), "wall_time_s": card.get("wall_time_total_s")}))
    return 0


def scenario_overrides(pairs: list[str]) -> dict[str, object]:
    """``FIELD=VALUE`` strings -> scenario field overrides; VALUE is read as a TOML value (``5``, ``true``,
    ``"manhattan"``), else taken as a bare string.  The scenario itself validates the values."""
    import tomllib

    from hybridnav.config import field_names

    out: dict[str, object] = {}
    for pair in pairs:
        name, sep, text = pair.partition("=")
        if not sep or name.strip() not in field_names():
            raise HybridnavError(f"--set takes FIELD=VALUE with a scenario field, got {pair!r}; fields: "
                                 f"{', '.join(field_names())}")
        try:
            out[name.strip()] = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            out[name.strip()] = text
    return out


def _train_sweep(args: argparse.Namespace) -> int:
    import json

    from hybridnav import sweep

    if args.scenario or args.out or args.resume or args.warm_start:
        raise HybridnavError("--sweep names its trials' scenarios, files and settings itself: give no scenario, "
                             "--out, --resume or --warm-start (set warm_start in the file's [train])")
    sw = sweep.load_sweep(args.sweep)
    results = sweep.run_sweep(sw, ray=args.ray, progress=not args.quiet)
    command = f"hybridnav train --sweep {args.sweep}" + (" --ray ADDRESS" if args.ray else "")
    path = sweep.write_summary(sw, results, command)
    for r in results:
        ev = r["card"].get("evaluation", {}).get("quick_eval", {})
        print(json.dumps({"checkpoint": r["trial"].out, "steps": r["card"].get("steps"),
                          "success_rate": ev.get("success_rate"), "any_hit_rate": ev.get("any_hit_rate"),
                          "wall_time_s": round(r["seconds"], 1), "host": r["host"], "retries": r["retries"]}))
    print(f"wrote {path}", file=sys.stderr)
    return 0


def _cmd_diagnose(args: argparse.Namespace) -> int:
    import json

    from hybridnav.agents import default_policy, greedy_policy, load_policy
    from hybridnav.config import load_scenario
    from hybridnav.evaluation import episode_seeds
    from hybridnav.imitation import move_diagnostics

    cfg = load_scenario(args.scenario)
    if args.greedy and args.checkpoint:
        raise HybridnavError("give --greedy or --checkpoint, not both (each fills the learned slot)")
    seeds = episode_seeds(args.seed, args.episodes)
    policy = (greedy_policy(cfg) if args.greedy else load_policy(args.checkpoint, cfg) if args.checkpoint
              else default_policy(cfg))
    res = move_diagnostics(cfg, policy, args.episodes, seeds[0])
    print(json.dumps({"scenario": cfg.name, "policy": repr(policy) if not args.greedy else "greedy",
                      "world_seeds": [seeds[0], seeds[-1]], **res}))
    return 0


def _cmd_explain(args: argparse.Namespace) -> int:
    from pathlib import Path

    from hybridnav import checks
    from hybridnav import explain as xai
    from hybridnav.agents import default_checkpoint, default_policy, make_controllers
    from hybridnav.agents.learned import PolicyNet, TorchPolicy, load_policy, random_policy_net
    from hybridnav.config import load_scenario
    from hybridnav.mission import play_cycle
    from hybridnav.world import new_world

    path = Path(args.target)
    from_state = args.target.endswith(".json") or (path.is_file() and path.suffix != ".toml")
    if from_state:
        if args.seed is not None or args.cycles is not None:
            raise HybridnavError("--seed and --cycles apply to a scenario; a state file is explained as saved")
        world = xai.load_state_world(path)
        cfg = world.config
    else:
        cfg = load_scenario(args.target)
        seed, cycles = args.seed or 0, checks.integer("--cycles", args.cycles or 0, 0)
        world = new_world(cfg, seed)
    policy: PolicyNet | TorchPolicy
    flown = None if args.checkpoint else default_policy(cfg)
    if args.checkpoint:
        policy = load_policy(args.checkpoint, cfg)
    elif isinstance(flown, TorchPolicy):
        # The policy the scenario's controllers fly with (what `run`, `eval` and `serve` use).
        policy = flown
        print(f"hybridnav: explaining the shipped checkpoint {default_checkpoint(cfg)}", file=sys.stderr)
    else:
        policy = random_policy_net(cfg, seed=0)
        print(f"hybridnav: note: scenario {cfg.name!r} has no shipped checkpoint: explaining an untrained "
              "PolicyNet (fixed-seed random initialisation, seed 0); pass --checkpoint PATH to explain "
              "trained weights", file=sys.stderr)
    if from_state:
        stem = f"{path.stem}-cycle{int(world.cycle[0])}"
    else:
        # The scenario's controllers fly the mission (with the checkpoint's policy in their learned
        # slot when one is given); the explained policy only looks at the final state.
        controllers = make_controllers(cfg, args.controller, policy=policy if isinstance(policy, TorchPolicy) else None)
        for _ in range(cycles):
            if world.done()[0]:
                print(f"hybridnav: note: the mission ended at cycle {int(world.cycle[0])}, before {cycles} cycles",
                      file=sys.stderr)
                break
            play_cycle(world, controllers)
        stem = f"{cfg.name}-seed{seed}-cycle{int(world.cycle[0])}"
    ex = xai.explain_drone(world, args.drone, policy, methods=args.methods, output=args.output,
                           lime_block=args.lime_block, lime_samples=args.lime_samples, progress=not args.quiet,
                           context={"checkpoint": args.checkpoint, "source": args.target})
    png, js = xai.write_outputs(ex, args.out, f"{stem}-drone{args.drone}")
    best = int(ex.order()[0])
    timing = ", ".join(f"{m.upper()} {d['seconds']:.2f} s" for m, d in ex.diagnostics.items())
    print(f"drone {args.drone} at cycle {ex.context['cycle']}: most probable {ex.action_names[best]} "
          f"(p={ex.probs[best]:.2f}); {timing}")
    print(png)
    print(js)
    return 0


def _cmd_eval(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from hybridnav import evaluation as ev

    documents = [f for f, on in (("--paper", args.paper), ("--learning", args.learning), ("--beyond", args.beyond))
                 if on]
    if len(documents) > 1:
        given = f"not both {documents[0]} and {documents[1]}" if len(documents) == 2 else "not all three"
        raise HybridnavError(f"give one of --paper, --learning and --beyond, {given} (each writes its own document)")
    if args.resume and not documents:
        raise HybridnavError("--resume goes with --paper, --learning or --beyond (it reads back the runs an "
                             "interrupted one left)")
    if args.results is not None and not (args.paper or args.beyond):
        raise HybridnavError("--results goes with --paper or --beyond (the document it writes)")
    if args.table is not None:
        if args.paper:
            ev.table_keys(args.table)  # an unknown name is refused before anything runs
        elif args.beyond:
            ev.beyond_table_keys(args.table)
        else:
            raise HybridnavError("--table goes with --paper or --beyond (it picks the tables of docs/results.md or "
                                 "docs/beyond.md to regenerate)")
    if args.chunk is not None and args.ray is None:
        raise HybridnavError("--chunk goes with --ray (episodes per Ray task)")
    if args.chunk is not None:
        from hybridnav.cluster import check_chunk

        check_chunk(args.chunk)
    if documents:
        flag = documents[0]
        if args.scenarios or args.json or args.checkpoint or args.greedy:
            raise HybridnavError(f"{flag} runs every row itself: give no scenarios, --json, --checkpoint or "
                                 "--greedy" + (" (use --checkpoint-dir for trained weights)" if args.paper else ""))
        if args.paper:
            path = ev.paper_report(episodes=args.episodes, seed=args.seed, workers=args.workers,
                                   reports_dir=Path(args.reports), checkpoint_dir=args.checkpoint_dir,
                                   progress=not args.quiet, resume=args.resume, ray=args.ray, chunk=args.chunk,
                                   tables=args.table, out=Path(args.results) if args.results else ev.RESULTS_PATH)
        elif args.beyond:
            if args.checkpoint_dir:
                raise HybridnavError("--beyond flies each role's default policy: --checkpoint-dir goes with --paper")
            path = ev.beyond_report(episodes=args.episodes, seed=args.seed, workers=args.workers,
                                    reports_dir=Path(args.reports), progress=not args.quiet, resume=args.resume,
                                    ray=args.ray, chunk=args.chunk, tables=args.table,
                                    out=Path(args.results) if args.results else ev.BEYOND_PATH)
        else:
            if args.checkpoint_dir:
                raise HybridnavError("--learning compares the shipped checkpoints: --checkpoint-dir goes with --paper")
            from hybridnav.learning_report import learning_report

            path = learning_report(episodes=args.episodes, seed=args.seed, workers=args.workers,
                                   reports_dir=Path(args.reports), progress=not args.quiet, resume=args.resume,
                                   ray=args.ray, chunk=args.chunk)
        print(path)
        return 0
    _check_policy_flags(args)
    if not args.scenarios:
        raise HybridnavError("give one or more scenarios to evaluate (see `hybridnav scenarios`), or --paper")
    results = []
    for name in args.scenarios:
        results.append(ev.evaluate(name, args.controller, args.episodes, args.seed, args.workers,
                                   checkpoint=args.checkpoint, greedy=args.greedy, compare_oracle=not args.no_oracle,
                                   progress=not args.quiet, ray=args.ray, chunk=args.chunk))
    paths = ev.write_reports(results, Path(args.reports))
    if args.json:
        print(json.dumps({r.scenario: r.public() for r in results}))
    else:
        print(ev.markdown_table(results), end="")
    for path in paths:
        print(f"wrote {path}", file=sys.stderr)
    return 0


def _cmd_serve(args: argparse.Namespace) -> int:
    # webui (viser) is imported here only: nothing else under hybridnav/ depends on it.
    try:
        from webui.app import is_loopback, serve
    except ModuleNotFoundError as e:
        raise HybridnavError(f"the web UI cannot be imported ({e}); install the project with "
                             "`pip install -e .` (make setup) so that the webui package is found") from None

    # A non-loopback host (or --auth, or any of the flags below) puts the token-checking proxy in
    # front of viser; on loopback without them the server is exactly as before.
    auth = None
    wanted = args.auth or args.token is not None or args.watch_token is not None or args.certfile is not None
    if wanted or args.keyfile is not None or not is_loopback(args.host):
        from webui.proxy import auth_settings

        auth = auth_settings(args.token, args.watch_token, args.certfile, args.keyfile)
        if auth.tls is None and not is_loopback(args.host):
            print(f"hybridnav: warning: --host {args.host} serves plain HTTP: the token and the mission travel in "
                  "clear text, readable by anyone on the network path; give --certfile/--keyfile for HTTPS, or "
                  f"keep the default host and tunnel from your machine: ssh -N -L {args.port}:127.0.0.1:{args.port} "
                  f"USER@SERVER, then open http://127.0.0.1:{args.port}/ on your machine", file=sys.stderr)
    serve(args.scenario, args.seed, host=args.host, port=args.port, checkpoint=args.checkpoint,
          play=not args.paused, state_dir=args.state_dir, auth=auth)
    return 0


def _cmd_plan(args: argparse.Namespace) -> int:
    import json
    import math
    from pathlib import Path

    from tqdm import tqdm

    from hybridnav import atomic, checks
    from hybridnav.agents.plan_tuning import tune_plan
    from hybridnav.config import load_scenario
    from hybridnav.evaluation import git_revision

    cfg = load_scenario(args.scenario)
    # Here as well as in the tuner: it checks them only after minutes of greedy planning.
    checks.integer("--moves", args.moves, 0)
    if not (args.temperature > 0 and math.isfinite(args.temperature)):
        raise HybridnavError(f"--temperature must be a number > 0, got {args.temperature!r}")
    out = Path(args.out)
    if out.suffix != ".json":
        raise HybridnavError(f"--out must be a .json file, got {str(out)!r}")
    bar = tqdm(total=args.moves, desc=f"plan {cfg.name}", unit="move", file=sys.stderr, disable=args.quiet)

    def progress(it: int, cur: float, best: float) -> None:
        bar.n = it
        bar.set_postfix(best=f"{best:.1f}", current=f"{cur:.1f}", refresh=True)

    start = None
    if args.start:
        from hybridnav.agents.coverage import load_plan_file, plan_fields

        fields, start = load_plan_file(args.start)
        if fields != plan_fields(cfg):
            bar.close()
            raise HybridnavError(f"--start {args.start} is a plan for other scenario fields than {cfg.name!r}'s")
    try:
        record = tune_plan(cfg, args.moves, seed=args.seed, progress=progress, start=start,
                           t_start=args.temperature)
    finally:
        bar.close()
    record["command"] = (f"hybridnav plan {args.scenario} --moves {args.moves} --seed {args.seed} --out {args.out}"
                         + (f" --start {args.start}" if args.start else "")
                         + (f" --temperature {args.temperature:g}" if args.temperature != 1.0 else ""))
    if args.start:
        # How the plan gone on from was made, so that the file says its whole history.
        prev = json.loads(Path(args.start).read_text(encoding="utf-8"))
        record["tuning"]["started"].update(command=prev.get("command"), tuning=prev.get("tuning"))
    record["code_revision"] = git_revision()
    atomic.write_json(out, record)
    obj = record["objective"]
    print(f"{out}: expected last sighting {obj['expected_last_seen']:.1f} cycles "
          f"(greedy {obj['greedy_expected_last_seen']:.1f}), {args.moves} moves in "
          f"{record['tuning']['wall_seconds']} s")
    return 0


def _cmd_curves(args: argparse.Namespace) -> int:
    from hybridnav.training import plot_learning_curves

    names = plot_learning_curves(args.checkpoints, args.out)
    print(f"wrote {args.out}: {', '.join(names)}")
    return 0


def _train_defaults() -> dict[str, Any]:
    """TrainConfig's field defaults (hybridnav.training imports torch only when training starts)."""
    import dataclasses

    from hybridnav.training import TrainConfig

    return {f.name: f.default for f in dataclasses.fields(TrainConfig) if f.default is not dataclasses.MISSING}


def build_parser() -> argparse.ArgumentParser:
    from hybridnav.agents import CONTROLLER_KINDS

    p = argparse.ArgumentParser(prog="hybridnav", description=DESCRIPTION)
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("scenarios", help="list the shipped scenarios")
    s.set_defaults(func=_cmd_scenarios)

    s = sub.add_parser("run", help="run one headless mission and print a one-line summary")
    s.add_argument("scenario", help="shipped scenario name or path to a .toml file")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--controller", choices=CONTROLLER_KINDS, default=CONTROLLER_KINDS[0])
    s.add_argument("--checkpoint", default=None, help="policy weights to use instead of the default")
    s.add_argument("--greedy", action="store_true", help=GREEDY_HELP)
    s.add_argument("--video", default=None, metavar="FILE", help="also write the mission as a video (.mp4 or .gif)")
    _add_video_options(s, "video-", "cycles")
    s.add_argument("--quiet", action="store_true", help="no progress bar (--video)")
    s.set_defaults(func=_cmd_run)

    s = sub.add_parser("video", help="play back a supervisor state file's history as a video (.mp4 or .gif)",
                       description="Draw every frame of the history a state file holds (Save file in the web "
                                   "supervisor) and write them as an MP4 (ffmpeg from imageio-ffmpeg) or a GIF.")
    s.add_argument("state", help="a state file written by the supervisor's Save file")
    s.add_argument("--out", required=True, help="the video to write, .mp4 or .gif")
    _add_video_options(s, "", "frames of the history")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=_cmd_video)

    # The defaults are TrainConfig's (declared once, in hybridnav/training.py); the help shows them.
    td = _train_defaults()
    s = sub.add_parser("train", help="train the paper's PPO policy on a scenario (long: see make train)")
    s.add_argument("scenario", nargs="?", help="shipped scenario name or path to a .toml file")
    s.add_argument("--steps", type=int, default=td["steps"], help="agent-steps of training (default %(default)s)")
    s.add_argument("--out", help="weights file to write, e.g. checkpoints/reach2d.pt")
    s.add_argument("--worlds", type=int, default=td["n_worlds"], help="worlds run in one batch (default %(default)s)")
    s.add_argument("--seed", type=int, default=td["seed"])
    s.add_argument("--eval-every", type=int, default=td["eval_every"],
                   help="agent-steps between checkpoint evaluations (default %(default)s)")
    s.add_argument("--eval-episodes", type=int, default=td["eval_episodes"])
    s.add_argument("--near-border-frac", type=float, default=td["near_border_frac"],
                   help="share of training targets next to the border (default 0.25 for reach)")
    s.add_argument("--resume", action="store_true", help="continue from the training state beside --out")
    s.add_argument("--warm-start", default=td["warm_start"],
                   help="'oracle' (DAgger imitation of the full-map oracle), 'greedy' (behaviour clone of the rule "
                        "expert) or a checkpoint to start from")
    s.add_argument("--sweep", default=None, metavar="FILE.toml",
                   help="train every trial of a sweep file (scenarios x variants x seeds, see hybridnav.sweep) "
                        "and write its summary table")
    s.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="with --sweep: train the trials as Ray tasks on the cluster at HOST:PORT (or 'auto')")
    s.add_argument("--action-mask", action="store_true",
                   help="build the fixed mask of moves across forbidden cells into the network")
    s.add_argument("--imitation-rounds", type=int, default=td["imitation_rounds"],
                   help="--warm-start oracle: DAgger rounds (default %(default)s)")
    s.add_argument("--imitation-worlds", type=int, default=td["imitation_worlds"],
                   help="--warm-start oracle: episodes per round (default %(default)s)")
    s.add_argument("--set", action="append", metavar="FIELD=VALUE",
                   help="override a scenario field for training, e.g. --set obs_levels=5 --set obs_level_step=1 "
                        "(the observation that sees every altitude a vertical move passes); repeatable")
    s.add_argument("--mix", default=None, metavar="SCENARIO,...",
                   help="--warm-start oracle: further scenarios (same observation) whose worlds the imitation flies "
                        "too, e.g. every obstacle count; the checkpoint is chosen on their mean")
    s.add_argument("--teacher-kl", type=float, default=td["teacher_kl"],
                   help="kickstarting: initial weight of KL(oracle || policy) in PPO's loss (0: plain PPO)")
    s.add_argument("--teacher-kl-steps", type=int, default=td["teacher_kl_steps"],
                   help="agent-steps over which --teacher-kl decays linearly to 0 (default: the whole run)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=_cmd_train)

    s = sub.add_parser("diagnose", help="judge every move of the policy alone against the oracle and greedy (JSON)",
                       description="Fly the learned slot's policy alone (argmax) on evaluation worlds (seeds as "
                                   "eval's: 1000000 + SEED + i) and report the share of its moves that are "
                                   "oracle-optimal, worse than the greedy policy's best, captures missed, hits.")
    s.add_argument("scenario", help="shipped scenario name or path to a .toml file")
    s.add_argument("--episodes", type=int, default=200)
    s.add_argument("--seed", type=int, default=0, help="offset of the evaluation seeds (default 0)")
    s.add_argument("--checkpoint", default=None, help="policy weights (default: the scenario's default policy)")
    s.add_argument("--greedy", action="store_true", help="judge the hand-written greedy policy instead")
    s.set_defaults(func=_cmd_diagnose)

    s = sub.add_parser("plan", help="tune a search scenario's sweep plan offline (long: see make plans)")
    s.add_argument("scenario", help="shipped scenario name or path to a .toml file (2D search, corner start)")
    s.add_argument("--moves", type=int, default=800_000, help="annealing moves tried (about 1 ms each)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--out", required=True, help="plan file to write, e.g. checkpoints/plans/search2d-groups-4.json")
    s.add_argument("--start", default=None, help="a plan file of the same scenario to go on tuning from")
    s.add_argument("--temperature", type=float, default=1.0,
                   help="starting temperature, in cycles of the objective (falls 100-fold over the moves)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=_cmd_plan)

    s = sub.add_parser("curves", help="plot the learning curves of the trained checkpoints")
    s.add_argument("--checkpoints", default="checkpoints", help="folder with *.curve.csv files")
    s.add_argument("--out", default="docs/learning_curves.png")
    s.set_defaults(func=_cmd_curves)

    s = sub.add_parser("explain", help="LIME / SHAP contributions per action of one drone's observation (PNG + JSON)",
                       description="Explain one drone's observation: a scenario played for --cycles cycles of a "
                                   "fresh mission (seed --seed), or a saved state file (JSON with a 'world' key).")
    s.add_argument("target", help="shipped scenario name, .toml path, or a saved state .json")
    s.add_argument("--seed", type=int, default=None, help="mission seed (scenario only; default 0)")
    s.add_argument("--cycles", type=int, default=None,
                   help="cycles to play before explaining (scenario only; default 0)")
    s.add_argument("--drone", type=int, default=0, help="index of the drone to explain")
    s.add_argument("--out", required=True, help="directory for the PNG and the JSON")
    s.add_argument("--methods", default="lime,shap", help="comma-separated: lime, shap")
    s.add_argument("--checkpoint", default=None,
                   help="policy weights to explain (default: the scenario's shipped checkpoint, else an "
                        "untrained network)")
    s.add_argument("--controller", choices=CONTROLLER_KINDS, default=CONTROLLER_KINDS[0],
                   help="who flies the drones during --cycles")
    s.add_argument("--output", choices=("logratio", "logits", "probs"), default="logratio",
                   help="what is explained: centred log-probabilities (default), logits, or probabilities")
    s.add_argument("--lime-block", type=int, default=1, help="LIME superpixel side in cells")
    s.add_argument("--lime-samples", type=int, default=1000, help="LIME neighbourhood size")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=_cmd_explain)

    s = sub.add_parser("eval", help="evaluate a controller over many episodes: the paper's metrics, reports/",
                       description="Evaluate a controller on scenarios over evaluation seeds (world seed "
                                   "1000000 + SEED + i for episode i; training uses seeds below 1000000). "
                                   "Writes JSON, Markdown and a plot per scenario under --reports.")
    s.add_argument("scenarios", nargs="*", metavar="SCENARIO", help="shipped scenario names or .toml paths")
    s.add_argument("--episodes", type=int, default=200)
    s.add_argument("--seed", type=int, default=0, help="offset of the evaluation seeds (default 0)")
    s.add_argument("--controller", choices=CONTROLLER_KINDS, default=CONTROLLER_KINDS[0])
    s.add_argument("--checkpoint", default=None, help="policy weights for the learned slot (default policy if none)")
    s.add_argument("--greedy", action="store_true", help=GREEDY_HELP)
    s.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    s.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="play the episodes as Ray tasks on the running cluster at HOST:PORT ('auto': the one "
                        "`ray start` made on this machine) instead of --workers; the same records")
    s.add_argument("--chunk", type=int, default=None,
                   help="with --ray: episodes per Ray task (default 10)")
    s.add_argument("--json", action="store_true", help="print one JSON object (scenario -> metrics) on stdout")
    s.add_argument("--no-oracle", action="store_true", help="skip the oracle run used for the path comparison")
    s.add_argument("--reports", default="reports", help="directory for the JSON / Markdown / PNG reports")
    s.add_argument("--paper", action="store_true", help="run every row of the paper's tables; rewrite docs/results.md")
    s.add_argument("--beyond", action="store_true",
                   help="every row beyond the paper (wind, sensing, fleets, crossing, detour views) with its "
                        "oracle's ceiling and its baseline; rewrite docs/beyond.md")
    s.add_argument("--table", nargs="+", default=None, metavar="NAME",
                   help="with --paper: run only these tables' rows (table1, table2, figure17, table3, table4, "
                        "table5) and rewrite only their sections of docs/results.md, the others kept as they are; "
                        "with --beyond: wind, sensing, fleets, cross, detour_view, flee_period (docs/beyond.md)")
    s.add_argument("--learning", action="store_true",
                   help="every reach row with its shipped checkpoint and with --greedy, alone and in the hybrid, "
                        "beside what training cost; rewrite docs/learning.md")
    s.add_argument("--resume", action="store_true",
                   help="with --paper, --learning or --beyond: read back the runs an earlier one left in "
                        "reports/paper (reports/learning, reports/beyond) when they were made by the same code (git "
                        "trees of hybridnav/ and checkpoints/, package versions) and command, and play only the others")
    s.add_argument("--results", default=None, metavar="FILE",
                   help="with --paper or --beyond: the document to write (default docs/results.md, "
                        "docs/beyond.md)")
    s.add_argument("--checkpoint-dir", default=None,
                   help="with --paper: use DIR/<scenario>.pt for a scenario's learned slot when it exists")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=_cmd_eval)

    s = sub.add_parser("serve", help="supervise a mission in the browser (viser web UI)",
                       description="Start a supervised mission and serve it at http://HOST:PORT: play, pause, "
                                   "step, travel in the history, save states, move drones, choose targets, "
                                   "explain decisions with LIME / SHAP.")
    s.add_argument("--scenario", default="reach2d-obstacles", help="shipped scenario name or path to a .toml file")
    s.add_argument("--seed", type=int, default=0, help="mission seed")
    s.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this machine only; 0.0.0.0 exposes it)")
    s.add_argument("--port", type=int, default=8080, help="port (the next free one if taken; the URL is printed)")
    s.add_argument("--checkpoint", default=None, help="policy weights for the learned slot (default policy if none)")
    s.add_argument("--state-dir", default="states", help="directory of the UI's Save file / Load file")
    s.add_argument("--paused", action="store_true", help="start paused instead of playing")
    s.add_argument("--auth", action="store_true",
                   help="put the token proxy in front on a loopback --host too (a non-loopback host always has "
                        "it, and so do the four options below); viser's own loopback port stays reachable from "
                        "this machine")
    s.add_argument("--token", default=None,
                   help="the control token, 16+ URL-safe characters (default: $HYBRIDNAV_TOKEN, else a random "
                        "one); the printed address carries it")
    s.add_argument("--watch-token", default=None,
                   help="a second token: its browsers see the mission, with every control disabled, and the "
                        "server ignores their commands")
    s.add_argument("--certfile", default=None, help="PEM certificate (chain): serve HTTPS and WSS")
    s.add_argument("--keyfile", default=None, help="its PEM private key (if not inside --certfile)")
    s.set_defaults(func=_cmd_serve)

    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    # Every command, as the Makefile's exports once did: training and evaluation allocate and free the same
    # tensors batch after batch (hybridnav/allocator.py says what it sets and why).
    from hybridnav.allocator import keep_freed_memory

    keep_freed_memory()
    try:
        return int(args.func(args) or 0)
    except HybridnavError as e:
        print(f"hybridnav: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
