"""A Stable-Baselines3 ``VecEnv`` over K worlds x N drones, in one numpy batch.

Slot ``i`` is drone ``i % N`` of world ``i // N``: all drones share one policy (parameter
sharing, as the paper trains one model for every drone).  A slot's episode ends when its drone
dies (``terminal_observation`` is its last view; the drone respawns on a free cell while its
world goes on), when its world ends (every target reached or escaped: every slot of the world
terminates), or at ``max_cycles`` (``TimeLimit.truncated`` is True, so SB3 bootstraps the value).
Finished worlds are regenerated at once from their own RNG.

Why not SuperSuit: with SB3 2.9 it mishandles seeding and never sets ``TimeLimit.truncated``.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from hybridnav.config import ScenarioConfig, load_scenario
from hybridnav.errors import HybridnavError
from hybridnav.render import DEFAULT_SIZE, TRAIL_CYCLES, FrameRenderer, check_size, picture_of, trails_of
from hybridnav.world import new_world, observe, observe_all, reset_world, step
from hybridnav.world.generate import respawn_drone


class HybridNavVecEnv(VecEnv):
    """K worlds x N drones as ``K * N`` SB3 environments.

    ``infos[i]`` holds, at the end of a slot's episode, ``terminal_observation``,
    ``TimeLimit.truncated``, ``is_success`` (its world reached every target), and
    ``episode = {"r": return, "l": cycles}`` like SB3's Monitor.

    ``render_mode="rgb_array"``: :meth:`get_images` gives a frame per slot, its world with the
    slot's drone ringed (SB3's ``render()`` tiles them; ``VecVideoRecorder`` records that).
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scenario: str | ScenarioConfig, n_worlds: int = 8, seed: int | None = None,
                 render_mode: str | None = None, render_size: int = DEFAULT_SIZE, **overrides: Any) -> None:
        self.config = load_scenario(scenario, **overrides)
        self.n_worlds = int(n_worlds)
        if self.n_worlds < 1:
            raise ValueError(f"n_worlds must be >= 1, got {n_worlds}")
        self.n_drones = self.config.n_drones
        if render_mode not in (None, "rgb_array"):
            raise HybridnavError(f"a VecEnv's render_mode must be None or 'rgb_array' (SB3 shows 'human' "
                                 f"through OpenCV from it), got {render_mode!r}")
        self.render_mode = render_mode
        self.render_size = check_size(render_size)
        self._renderer: FrameRenderer | None = None
        # Each world's positions per cycle since it started, for the trails (kept only when rendering).
        self._trails: list[deque[tuple[np.ndarray, np.ndarray]]] = [deque(maxlen=TRAIL_CYCLES)
                                                                     for _ in range(self.n_worlds)]
        obs_space = spaces.Box(-1.0, 1.0, self.config.obs_shape, dtype=np.float32)
        super().__init__(self.n_worlds * self.n_drones, obs_space, spaces.Discrete(self.config.n_actions))
        self.world = new_world(self.config, seed, batch=self.n_worlds)
        self._actions = np.zeros((self.n_worlds, self.n_drones), dtype=np.int64)
        self._ep_return = np.zeros(self.num_envs)
        self._ep_length = np.zeros(self.num_envs, dtype=np.int64)

    # ----- the VecEnv protocol ------------------------------------------------------------
    def reset(self) -> np.ndarray:
        seeds = self._seeds
        if seeds[0] is not None:
            # One seed per world, taken from its first slot (SB3's seed() numbers every slot).
            first = [seeds[b * self.n_drones] for b in range(self.n_worlds)]
            self.world = new_world(self.config, [None if s is None else int(s) for s in first])
        else:
            for b in range(self.n_worlds):
                reset_world(self.world, b)
        self._reset_seeds()
        self._reset_options()
        self._ep_return[:] = 0.0
        self._ep_length[:] = 0
        for b in range(self.n_worlds):
            self._trails[b].clear()
        self._note_trails()
        return observe_all(self.world).reshape(self.num_envs, *self.config.obs_shape)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions[:] = np.asarray(actions, dtype=np.int64).reshape(self.n_worlds, self.n_drones)

    def step_wait(self) -> VecEnvStepReturn:
        w, cfg, N = self.world, self.config, self.n_drones
        ev = step(w, self._actions)
        rewards = ev.reward.reshape(-1).astype(np.float32)
        world_over = w.done()                                             # (K,)
        timeout = (w.cycle >= cfg.max_cycles) & ~world_over
        died = ev.hit                                                     # (K, N)
        slot_term = (died | world_over[:, None]).reshape(-1)
        slot_trunc = np.repeat(timeout, N) & ~slot_term
        dones = slot_term | slot_trunc
        self._ep_return += rewards
        self._ep_length += 1
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        done_idx = np.flatnonzero(dones)
        if done_idx.size:
            b_idx, n_idx = np.divmod(done_idx, N)
            term_obs = observe(w, b_idx, n_idx)
            success = w.success()
            for k, i in enumerate(done_idx):
                b = int(b_idx[k])
                infos[i] = {
                    "terminal_observation": term_obs[k],
                    "TimeLimit.truncated": bool(slot_trunc[i]),
                    "is_success": bool(world_over[b] and success[b]),
                    "episode": {"r": float(self._ep_return[i]), "l": int(self._ep_length[i])},
                }
            self._ep_return[done_idx] = 0.0
            self._ep_length[done_idx] = 0
            for wb in np.flatnonzero(world_over | timeout):
                reset_world(w, int(wb))
                self._trails[int(wb)].clear()
            respawn = died & ~(world_over | timeout)[:, None]
            for b, n in zip(*np.nonzero(respawn)):
                respawn_drone(w, int(b), int(n))
        self._note_trails()
        obs = observe_all(w).reshape(self.num_envs, *cfg.obs_shape)
        return obs, rewards, dones, infos

    def _note_trails(self) -> None:
        if self.render_mode is None:
            return
        w = self.world
        for b, trail in enumerate(self._trails):
            trail.append((w.pos[b].copy(), w.alive[b].copy()))

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        return [getattr(self, method_name)(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """A frame per slot (``render_mode="rgb_array"``): slot i's world, drone i % N ringed."""
        if self.render_mode != "rgb_array":
            return [None for _ in range(self.num_envs)]
        if self._renderer is None:
            self._renderer = FrameRenderer(self.config, self.render_size)
        out: list[np.ndarray | None] = []
        for b, trail in enumerate(self._trails):
            tr = trails_of([p for p, _ in trail], [a for _, a in trail]) if trail else None
            for n in range(self.n_drones):
                out.append(self._renderer.render(picture_of(self.world, b, trails=tr, highlight=n)))
        return out


def make_vec_env(scenario: str | ScenarioConfig, n_worlds: int = 8, seed: int | None = None,
                 **overrides: Any) -> HybridNavVecEnv:
    """Convenience constructor (``hybridnav.vecenv.make_vec_env("reach2d", 16, seed=0)``);
    ``render_mode`` and ``render_size`` are taken like the PettingZoo env's."""
    return HybridNavVecEnv(scenario, n_worlds=n_worlds, seed=seed, **overrides)
