"""The drone world as a PettingZoo AEC environment, for third-party MARL trainers.

``env(**kwargs)`` is the wrapped environment (PettingZoo's order-enforcing wrapper),
``raw_env(**kwargs)`` the bare one. Keyword arguments:

- ``preset`` (``"paper"``), ``overrides`` (``["world.n_drones=3", ...]``, or one
  string for one override): the config, as on the command line (see ``uavmeta config
  fields``);
- ``seed`` (0): the world, an integer in 0..2**32-1 (ValueError otherwise). Seed s is
  the world of ``uavmeta instance --seed s`` and of training seed s: layout
  ``fold_in(key(s), 0)``, task 1, realization 2 (the same draws; built by one compiled
  program, its times and delays agree with an op-by-op build to float32 rounding,
  about 2e-6 relative). ``reset(seed=s)`` switches to world s
  (the same check). In ``fixed`` mode every reset replays the
  world's realization; in ``resample`` mode every reset draws a fresh realization of
  its task (episode e uses ``fold_in(key(s), 1000 + e)``);
- ``reward`` (``"team"``): ``"team"`` gives every drone still deciding the team service
  of each step (sum of the drones' ``mu``), ``"individual"`` each drone its own ``mu``;
- ``render_mode`` (None or ``"rgb_array"``): `render` returns the map as an RGB array.

Agents are ``drone_0 .. drone_{N-1}``. `agent_selection` is the drone whose decision
comes next in simulated time (`uavmeta.env.step`): at time 0 the drones decide in index
order, afterwards the drone that lands at a cluster next decides on landing. A drone
that chooses home (or is sent home by the mask) is terminated; it gets its last turn
with a ``None`` action, as PettingZoo's dead-step convention asks.

Observation of a drone (Gymnasium ``Dict``): ``"observation"`` [C+3] float32, its own
state ``[one_hot(l, C+1), tau / T, k / K]`` (docs/model.md section 5), and
``"action_mask"`` [C+1] int8, the allowed actions (index C = home). Actions are
``Discrete(C + 1)``; a masked action sends the drone home, as in the simulator.

The rules are those of the JAX core, which this adapter calls through the jitted
`uavmeta.env.step`; summed individual rewards of an episode equal its G (tested against
`uavmeta.env.core.rollout`). docs/env.md shows how to plug it into a trainer.
"""

from __future__ import annotations

import functools
import operator

import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv
from pettingzoo.utils import wrappers

from uavmeta.config import load_config
from uavmeta.env.core import drone_state, make_env_params
from uavmeta.env.step import reset as env_reset
from uavmeta.env.step import step as env_step
from uavmeta.scenario.tasks import sample_realization
from uavmeta.scenario.worlds import seed_layout, seed_realization, seed_task

__all__ = ["UavmetaAEC", "env", "raw_env"]


def _world_seed(seed) -> int:
    """`seed` as a world seed: an integer (Python or NumPy, not a bool) in 0..2**32-1,
    the seeds of ``uavmeta instance --seed``; ValueError naming ``seed`` otherwise (1.5
    would silently become world 1, and -1 is no seed of the command line)."""
    try:
        if isinstance(seed, bool):
            raise TypeError
        value = operator.index(seed)
    except TypeError:
        raise ValueError(f"seed: expected an integer in 0..2**32-1, got {seed!r}") from None
    if not 0 <= value < 2**32:
        raise ValueError(f"seed: must be in 0..2**32-1, got {value}")
    return value


@functools.cache
def _jitted():
    return jax.jit(env_reset), jax.jit(env_step)


@functools.lru_cache(maxsize=8)
def _world_builder(cfg):
    """``build(world_seed, episode) -> (layout, EnvParams)`` of config `cfg`, jitted: a
    reset drew its world op by op, about a dozen small compilations each time (0.5 s a
    reset against under 10 ms for a whole episode's steps; trial 36). The episode
    counter matters in ``resample`` mode only."""
    resample = cfg.tasks.mode == "resample"

    def build(world_seed, episode):
        key = jax.random.key(world_seed)
        layout, task = seed_layout(key, cfg), seed_task(key, cfg)
        if resample:
            real = sample_realization(jax.random.fold_in(key, 1000 + episode), layout, task, cfg)
        else:
            real = seed_realization(key, layout, task, cfg)
        return layout, make_env_params(layout, real, cfg)

    return jax.jit(build)


def env(
    preset: str = "paper",
    overrides: list[str] | tuple[str, ...] | str = (),
    seed: int = 0,
    reward: str = "team",
    render_mode: str | None = None,
) -> AECEnv:
    """The AEC environment wrapped in PettingZoo's order enforcing wrapper.

    `preset` and `overrides` (``section.field=value`` strings; one string is one
    override) give the config; `seed` (0..2**32-1) the world, as training seed s;
    `reward` ``"team"`` or ``"individual"``; `render_mode` None or ``"rgb_array"``.
    The module docstring says what each means, and what agents observe and do.
    """
    return wrappers.OrderEnforcingWrapper(UavmetaAEC(preset, overrides, seed, reward, render_mode))


class UavmetaAEC(AECEnv):
    """PettingZoo AEC environment of the uavmeta drone world (module docstring)."""

    metadata = {"name": "uavmeta_v0", "render_modes": ["rgb_array"], "is_parallelizable": False}

    def __init__(
        self,
        preset: str = "paper",
        overrides: list[str] | tuple[str, ...] | str = (),
        seed: int = 0,
        reward: str = "team",
        render_mode: str | None = None,
    ):
        super().__init__()
        if reward not in ("team", "individual"):
            raise ValueError(f"reward: {reward!r} is not one of 'team', 'individual'")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode: {render_mode!r} is not None or 'rgb_array'")
        world_seed = _world_seed(seed)
        self.cfg = load_config(preset, overrides)
        self.reward_mode = reward
        self.render_mode = render_mode
        w = self.cfg.world
        self.n_clusters = w.n_clusters
        self.possible_agents = [f"drone_{n}" for n in range(w.n_drones)]
        self._index = {a: n for n, a in enumerate(self.possible_agents)}
        obs_space = spaces.Dict(
            {
                "observation": spaces.Box(0.0, 1.0, (w.n_clusters + 3,), np.float32),
                "action_mask": spaces.Box(0, 1, (w.n_clusters + 1,), np.int8),
            }
        )
        self.observation_spaces = {a: obs_space for a in self.possible_agents}
        self.action_spaces = {a: spaces.Discrete(w.n_clusters + 1) for a in self.possible_agents}
        self._world_seed = world_seed
        self._episode = 0
        self._world = None

    def observation_space(self, agent):
        """`agent`'s observation space: a `Dict` of ``"observation"`` `Box` [C+3] float32 and
        ``"action_mask"`` `Box` [C+1] int8 (see the module docstring)."""
        return self.observation_spaces[agent]

    def action_space(self, agent):
        """The `Discrete` space of `agent`'s actions: a cluster index, or C for the depot."""
        return self.action_spaces[agent]

    # ------------------------------------------------------------------ the world

    def _make_world(self):
        """(layout, EnvParams) of this episode: in ``fixed`` mode the world seed's one
        realization, built once per seed; in ``resample`` mode a fresh one."""
        resample = self.cfg.tasks.mode == "resample"
        if not resample and self._world is not None and self._world[0] == self._world_seed:
            return self._world[1]
        world = _world_builder(self.cfg)(
            np.uint32(self._world_seed), np.uint32(self._episode if resample else 0)
        )
        self._world = (self._world_seed, world)
        return world

    def _obs_of(self, obs) -> dict:
        return {
            "observation": np.asarray(obs["observation"], np.float32),
            "action_mask": np.asarray(obs["action_mask"], np.int8),
        }

    # ------------------------------------------------------------------ AEC API

    def reset(self, seed: int | None = None, options: dict | None = None) -> None:
        """Start an episode (world `seed` if given; see the module docstring)."""
        if seed is not None:
            self._world_seed, self._episode = _world_seed(seed), 0
        self.layout, self.params = self._make_world()
        self._episode += 1
        reset_fn, _ = _jitted()
        obs, self._state = reset_fn(jax.random.key(0), self.params)
        self.agents = list(self.possible_agents)
        self.rewards = {a: 0.0 for a in self.agents}
        self._cumulative_rewards = {a: 0.0 for a in self.agents}
        self.terminations = {a: False for a in self.agents}
        self.truncations = {a: False for a in self.agents}
        self.infos = {a: {} for a in self.agents}
        self._routes = {a: [] for a in self.agents}
        home = self._home_obs()  # the same for every drone: computed once per reset
        self._observations = {a: {k: v.copy() for k, v in home.items()} for a in self.agents}
        self._select(obs)

    def _home_obs(self) -> dict:
        """The observation of a drone at O at time 0 that has not decided yet."""
        n_loc = self.n_clusters + 1
        t = self.params.mission_time  # at O (location C) at time 0, before any flight
        state = drone_state(n_loc - 1, jnp.zeros((), t.dtype), 0, t, n_loc, self.params.max_steps)
        state = np.asarray(state, np.float32)
        mask = np.zeros(n_loc, np.int8)
        mask[-1] = 1
        return {"observation": state, "action_mask": mask}

    def _select(self, obs) -> None:
        n = int(obs["drone"])
        if n < len(self.possible_agents):
            agent = self.possible_agents[n]
            self._observations[agent] = self._obs_of(obs)
            self.agent_selection = agent
        self._deads_step_first()

    def observe(self, agent):
        """`agent`'s current observation: ``{"observation": [C+3] float32, "action_mask":
        [C+1] int8}``."""
        return self._observations[agent]

    def step(self, action) -> None:
        """Apply the action of `agent_selection` (None for a terminated drone)."""
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            self._was_dead_step(action)
            return
        mask = self._observations[agent]["action_mask"]
        if action is None:  # None is the dead step's action; a live drone needs a cluster
            raise ValueError(f"step: {agent} is still flying; None is for a terminated drone")
        try:  # a Python or NumPy integer, or a 0-d integer array of NumPy, JAX, torch ...
            value = np.asarray(action)
        except Exception:  # noqa: BLE001 - whatever cannot become an array is no integer
            value = np.asarray(None)
        if value.shape != () or value.dtype.kind not in "iu":
            raise TypeError(
                f"step: an action of Discrete({self.n_clusters + 1}) is an integer, got "
                f"{type(action).__name__} {action!r}"
            )
        a = int(value)
        legal = a if 0 <= a <= self.n_clusters and mask[a] else self.n_clusters
        self._routes[agent].append(legal)
        _, step_fn = _jitted()
        obs, self._state, reward, done, _ = step_fn(
            jax.random.key(0), self._state, jnp.int32(legal), self.params
        )
        reward = np.asarray(reward, np.float64)
        self._cumulative_rewards[agent] = 0.0
        for other in self.agents:
            n = self._index[other]
            if self.reward_mode == "team":
                self.rewards[other] = float(reward.sum())
            else:
                self.rewards[other] = float(reward[n])
        if legal == self.n_clusters:
            self.terminations[agent] = True
        if bool(done):
            for other in self.agents:
                self.terminations[other] = True
        self._accumulate_rewards()
        self._select(obs)

    def render(self):
        """The map as an RGB array [H, W, 3] uint8 (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            return None
        from uavmeta._plot import DEPOT_COLOR, drone_style, new_figure

        clusters = np.asarray(self.layout.clusters)
        users = np.asarray(self.layout.user_xy)
        fig, ax = new_figure(figsize=(4, 4), dpi=80)
        ax.scatter(users[:, 0], users[:, 1], s=2, c="0.7")
        ax.scatter(clusters[:, 0], clusters[:, 1], s=30, marker="s", c="k")
        ax.scatter([0], [0], s=60, marker="*", c=DEPOT_COLOR)
        for n, agent in enumerate(self.possible_agents):
            pts = [(0.0, 0.0)] + [
                tuple(clusters[c]) if c < self.n_clusters else (0.0, 0.0)
                for c in self._routes.get(agent, [])
            ]
            xs, ys = zip(*pts, strict=True)
            ax.plot(xs, ys, lw=1.2, ms=3, **drone_style(n))
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        fig.canvas.draw()
        return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        """Nothing to release: the world lives in host and device arrays only."""


raw_env = UavmetaAEC
"""The bare AEC environment (PettingZoo's name for it), with the arguments of `env`."""
