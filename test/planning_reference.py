"""The planner's generative model built in pymdp 1.0.4 (the reference the tests compare to)."""

from __future__ import annotations

import numpy as np

from saccade_ros.planning.model import (
    OBS_NOT_VISIBLE,
    A_dependencies,
    B_dependencies,
    GenerativeModel,
    block_observations,
    build_A,
    build_B,
    build_C,
    build_D,
)


class PymdpReference:
    """pymdp Agent on the same A, B, C, D: factorised, categorical_obs, policy_len=1, jitted."""

    def __init__(self, model: GenerativeModel, fixation: int = 0) -> None:
        import jax
        import jax.numpy as jnp
        from pymdp.agent import Agent

        self.model = model
        self._jnp = jnp
        # float32, pymdp's default. In float64, mathematically tied fixations differ by
        # rounding (~1e-15) and pymdp's argmax then picks by rounding, not the lowest id.
        A = [jnp.asarray(a, jnp.float32) for a in build_A(model)]
        B = [jnp.asarray(b, jnp.float32) for b in build_B(model)]
        C = [jnp.asarray(c, jnp.float32) for c in build_C(model)]
        D = [jnp.asarray(d, jnp.float32) for d in build_D(model, fixation)]
        self.agent = Agent(
            A,
            B,
            C=C,
            D=D,
            A_dependencies=A_dependencies(model),
            B_dependencies=B_dependencies(model),
            policy_len=1,
            categorical_obs=True,
            action_selection="deterministic",
        )
        self.prior = [d[None] for d in self.agent.D] if self.agent.D[0].ndim == 1 else self.agent.D
        self._infer_states = jax.jit(lambda ag, o, p: ag.infer_states(o, p))
        self._infer_policies = jax.jit(lambda ag, qs: ag.infer_policies(qs))
        self._sample = jax.jit(lambda ag, q_pi: ag.sample_action(q_pi))
        self._update_prior = jax.jit(lambda ag, a, qs: ag.update_empirical_prior(a, qs))

    def observation(self, fixation: int, cell_conf: np.ndarray, weight: float = 1.0) -> list:
        """pymdp observation list: one categorical per block modality, then the fixation.

        ``weight`` < 1 tempers the evidence: a visible block's observation becomes
        ``w * [1-c, c, 0] + (1 - w) * [0, 0, 1]`` ("not visible" has the same likelihood,
        eps, under both states where the block is in view, so it only dilutes).
        """
        jnp, n = self._jnp, self.model.num_blocks
        obs_blocks = block_observations(self.model, fixation, cell_conf)
        visible = self.model.visible[fixation]
        obs_blocks[visible] *= weight
        obs_blocks[visible, OBS_NOT_VISIBLE] += 1.0 - weight
        proprio = np.zeros(n)
        proprio[fixation] = 1.0
        obs = [jnp.asarray(o[None], jnp.float32) for o in obs_blocks]
        obs.append(jnp.asarray(proprio[None], jnp.float32))
        return obs

    def infer(self, obs: list) -> tuple:
        """The jitted ``infer_states`` + ``infer_policies``: returns (qs, q_pi, neg_efe)."""
        qs = self._infer_states(self.agent, obs, self.prior)
        q_pi, neg_efe = self._infer_policies(self.agent, qs)
        return qs, q_pi, neg_efe

    def advance(self, qs: list, q_pi) -> int:
        """Choose the action (deterministic) and set the empirical prior for the next step."""
        action = self._sample(self.agent, q_pi)
        self.prior = self._update_prior(self.agent, action, qs)
        return int(np.asarray(action)[0, 0])

    def step(
        self, fixation: int, cell_conf: np.ndarray, weight: float = 1.0
    ) -> tuple[np.ndarray, np.ndarray, int]:
        """One pymdp step; returns (P(present) per block (N,), neg_efe (P,), chosen fixation)."""
        n = self.model.num_blocks
        qs, q_pi, neg_efe = self.infer(self.observation(fixation, cell_conf, weight))
        choice = self.advance(qs, q_pi)
        belief = np.array([np.asarray(qs[1 + i])[0, -1, 1] for i in range(n)], np.float64)
        return belief, np.asarray(neg_efe, np.float64)[0], choice
