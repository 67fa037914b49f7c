"""A session's full state as plain JSON, and a state read back (from a file or a save) validated.

The full state is ``{"world": World.to_dict(), "controllers": [each controller's state_dict()],
"controller": kind, "counters": {"modes": {mode: count}, "cycles_played": n, "edits": n},
"seed": seed}``: what restores a mission exactly, RNG and controller memories included.  A state
read back is user input: :func:`parse_state` checks its shape and values, :func:`load_controllers`
proves that the controllers' memories play on before anything is installed.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any, NamedTuple

from hybridnav.agents import CONTROLLER_KINDS, Controller, Policy, make_controllers
from hybridnav.checks import choice, integer, is_integer
from hybridnav.config import ScenarioConfig
from hybridnav.errors import HybridnavError
from hybridnav.mission import play_cycle
from hybridnav.world import World, new_world
from hybridnav.world.generate import warm_kernels

#: cycles a loaded state plays on copies before it is accepted (see :func:`load_controllers`)
TRIAL_CYCLES = 3


def new_counters() -> dict[str, Any]:
    """The counters of a mission that has not played yet."""
    return {"modes": {}, "cycles_played": 0, "edits": 0}


def check_seed(value: Any) -> int:
    return integer("seed", value, 0, 2**63 - 1)


def check_kind(kind: Any) -> str:
    return str(choice("controller", kind, CONTROLLER_KINDS))


def json_copy(obj: Any, what: str) -> Any:
    """A deep copy through JSON: proves the object is plain JSON and shares nothing with it."""
    try:
        return json.loads(json.dumps(obj))
    except (TypeError, ValueError) as e:
        raise TypeError(f"{what} is not plain JSON: {e}") from None


def state_dict(world: World, controllers: Sequence[Controller], kind: str, counters: dict[str, Any], seed: int,
               include_config: bool = True) -> dict[str, Any]:
    """The full state (see the module's docstring); ``include_config=False`` leaves out the world's
    config (history frames share one)."""
    w = world.to_dict()
    if not include_config:
        del w["config"]
    return {
        "world": w,
        "controllers": [json_copy(c.state_dict(), f"controller {i} memory") for i, c in enumerate(controllers)],
        "controller": kind,
        "counters": json_copy(counters, "counters"),
        "seed": seed,
    }


class ParsedState(NamedTuple):
    """A validated full state; the memories are not loaded into controllers yet."""

    world: World
    kind: str
    memories: list[dict[str, Any]]
    counters: dict[str, Any]
    seed: int


def _is_count(v: Any) -> bool:
    # JSON integers only (a file holds no numpy types); a bool is not a count
    return is_integer(v) and v >= 0


def parse_state(state: Any, source: str) -> ParsedState:
    """Validate a full state read from ``source`` (named in every refusal, a HybridnavError)."""
    if not isinstance(state, dict):
        raise HybridnavError(f"{source}: a state must be a JSON object")
    for key in ("world", "controllers", "controller", "counters", "seed"):
        if key not in state:
            raise HybridnavError(f"{source}: state lacks {key!r}")
    try:
        world = World.from_dict(state["world"])
    except HybridnavError as e:
        raise HybridnavError(f"{source}: {e}") from None
    if world.batch != 1:
        raise HybridnavError(f"{source}: a session world holds one mission, found a batch of {world.batch}")
    kind = state["controller"]
    if kind not in CONTROLLER_KINDS:
        raise HybridnavError(f"{source}: controller must be one of {', '.join(CONTROLLER_KINDS)}, got {kind!r}")
    mem = state["controllers"]
    if not isinstance(mem, list) or len(mem) != world.n_drones or not all(isinstance(m, dict) for m in mem):
        raise HybridnavError(f"{source}: 'controllers' must be a list of {world.n_drones} objects, "
                             "one per drone")
    counters = state["counters"]
    ok = (isinstance(counters, dict) and isinstance(counters.get("modes"), dict)
          and all(isinstance(k, str) and _is_count(v) for k, v in counters["modes"].items())
          and _is_count(counters.get("cycles_played")) and _is_count(counters.get("edits", 0)))
    if not ok:
        raise HybridnavError(f"{source}: 'counters' must be {{'modes': {{mode: count}}, 'cycles_played': count, "
                             "'edits': count}}")
    try:
        seed = check_seed(state["seed"])
    except HybridnavError as e:
        raise HybridnavError(f"{source}: {e}") from None
    return ParsedState(world, kind, mem, {"modes": dict(counters["modes"]), "cycles_played": counters["cycles_played"],
                                          "edits": counters.get("edits", 0)}, seed)


def load_controllers(world: World, kind: str, mem: list[dict[str, Any]], policy: Policy,
                     source: str) -> list[Controller]:
    """Controllers of ``kind`` holding the memories ``mem``, refused unless they can fly ``world``.

    A controller's ``load_state_dict`` checks the shape of its memory, not every value's type
    or range (a lane index, a counter that is a string), and a bad value only fails once a
    cycle uses it.  So the loaded state also plays :data:`TRIAL_CYCLES` cycles on copies of
    the world and of the controllers: a state file that would stop the mission at its first
    Step is refused here, with the reason, and nothing changes.

    Args:
        world: the state's world (not changed).
        kind: a controller kind of :data:`hybridnav.agents.CONTROLLER_KINDS`.
        mem: one memory per drone, as ``state_dict`` wrote it.
        policy: the policy of the controllers' learned slot.
        source: what the state came from, named in a refusal.
    """
    def build(memories: list[dict[str, Any]]) -> list[Controller]:
        controllers = make_controllers(world.config, kind, policy=policy)
        for i, (c, sd) in enumerate(zip(controllers, memories)):
            try:
                c.load_state_dict(sd)
            except HybridnavError as e:
                raise HybridnavError(f"{source}: controller {i} memory: {e}") from None
            except (KeyError, TypeError, ValueError, IndexError, AttributeError, OverflowError) as e:
                raise HybridnavError(f"{source}: controller {i} memory is not valid for the {kind!r} "
                                     f"controller ({type(e).__name__}: {e})") from None
        return controllers

    controllers = build(mem)
    # Independent copies: a controller may keep (and later mutate) lists of the dict it loaded.
    trial_world = World.from_dict(world.to_dict())
    trial = build([json_copy(m, "controller memory") for m in mem])
    try:
        for _ in range(TRIAL_CYCLES):
            if trial_world.done()[0]:
                break
            play_cycle(trial_world, trial)
    except HybridnavError as e:
        raise HybridnavError(f"{source}: the state does not play on: {e}") from None
    except Exception as e:  # noqa: BLE001 - any failure here comes from the file's values
        raise HybridnavError(f"{source}: the controllers' memory does not fit this world; playing on "
                             f"fails with {type(e).__name__}: {e}") from None
    return controllers


def build_mission(cfg: ScenarioConfig, seed: int, kind: str, policy: Policy) -> tuple[World, list[Controller]]:
    """A new mission's world and controllers, with the kernels and the sweep plan warmed up."""
    controllers = make_controllers(cfg, kind, policy=policy)
    warm_kernels(cfg)
    sweep = getattr(controllers[0], "sweep", None) if controllers else None
    if sweep is not None:
        # The prior-greedy plan takes about a second: built while the supervisor looks at the
        # new mission, not at its first cycle (which waits for it if it comes sooner).
        from hybridnav.agents.rules import warm_sweep_plans

        warm_sweep_plans(cfg, str(sweep.pattern))
    return new_world(cfg, seed), controllers
