"""The ``hybridnav`` command.

Each subcommand is a ``_cmd_<name>(args)`` function registered in :func:`build_parser`; heavy
imports happen inside them so ``hybridnav scenarios`` stays instant.  A
:class:`~hybridnav.errors.HybridnavError` anywhere is printed on one line and exits with 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from hybridnav.errors import HybridnavError


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from hybridnav.config import load_scenario, scenario_names

    names = scenario_names()
    width = max(len(n) for n in names)
    for name in names:
        cfg = load_scenario(name)
        print(f"{name:<{width}}  {cfg.description}")
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from hybridnav.agents import make_controllers
    from hybridnav.config import load_scenario
    from hybridnav.mission import run_episode
    from hybridnav.world import new_world

    cfg = load_scenario(args.scenario)
    policy = None
    if getattr(args, "checkpoint", None):
        from hybridnav.agents import load_policy  # type: ignore[attr-defined]

        policy = load_policy(args.checkpoint, cfg)
    controllers = make_controllers(cfg, args.controller, policy=policy)
    world = new_world(cfg, args.seed)
    result = run_episode(world, controllers, seed=args.seed)
    print(f"{cfg.name} seed {args.seed} [{args.controller}] {result.summary()}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from hybridnav.agents import CONTROLLER_KINDS

    p = argparse.ArgumentParser(prog="hybridnav", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("scenarios", help="list the shipped scenarios")
    s.set_defaults(func=_cmd_scenarios)

    s = sub.add_parser("run", help="run one headless mission and print a one-line summary")
    s.add_argument("scenario", help="shipped scenario name or path to a .toml file")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--controller", choices=CONTROLLER_KINDS, default=CONTROLLER_KINDS[0])
    s.add_argument("--checkpoint", default=None, help="policy weights to use instead of the default")
    s.set_defaults(func=_cmd_run)

    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except HybridnavError as e:
        print(f"hybridnav: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
