"""Agent checkpoints without pickle: the policy's, the multipliers' and the observation
normalisation's tensors as safetensors, the spaces and shapes as JSON.

SB3's ``model.zip`` deserialises parts of itself with cloudpickle, so loading a shared run could
run code. A run folder holds ``agent.safetensors`` and ``agent.json`` instead; loading builds the
policy from the recorded spaces and reads only tensors. A folder with only a ``model.zip`` is
refused, never opened. The optimiser states are not kept: a checkpoint is for acting and
evaluating, not for resuming training.

>>> save_agent(model, "runs/lag")  # doctest: +SKIP
>>> agent = load_agent("runs/lag")  # doctest: +SKIP
>>> action, _ = agent.predict(observation, deterministic=True)  # doctest: +SKIP
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

WEIGHTS, SIDECAR = "agent.safetensors", "agent.json"
FORMAT = "neupro-gym/agent"
PICKLED = "model.zip"


class AgentCheckpointError(ValueError):
    """A run folder whose agent cannot be loaded safely (missing, damaged, or pickled)."""


@dataclass
class Agent:
    """A loaded agent: its policy, multipliers, and the observation normalisation it trained
    with (VecNormalize's running mean and variance, or none), applied by :meth:`predict`."""

    policy: Any
    multipliers: dict[str, Any] = field(default_factory=dict)
    obs_mean: np.ndarray | None = None
    obs_var: np.ndarray | None = None
    clip_obs: float = 10.0
    epsilon: float = 1e-8

    def normalize(self, observation: np.ndarray) -> np.ndarray:
        if self.obs_mean is None or self.obs_var is None:
            return observation
        scaled = (observation - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon)
        return np.clip(scaled, -self.clip_obs, self.clip_obs).astype(np.float32)

    def predict(self, observation: np.ndarray, deterministic: bool = True):
        """The policy's action for a raw (unnormalised) observation, as SB3's ``predict``."""
        return self.policy.predict(self.normalize(observation), deterministic=deterministic)


def save_agent(model, folder: str | Path) -> Path:
    """Write ``model``'s policy (with its multipliers and its VecNormalize observation statistics,
    where it has them) into ``folder``; returns the weights' path."""
    import torch
    from safetensors.torch import save_file

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    parts = {
        "policy": model.policy,
        "lagrange": getattr(model, "lagrange", None),
        "cost_critic": getattr(model, "cost_critic", None),  # SAC-Lagrangian's
    }
    tensors = {
        f"{part}.{key}": value.detach().cpu().contiguous()
        for part, module in parts.items()
        if module is not None
        for key, value in module.state_dict().items()
    }
    normalize = model.get_vec_normalize_env()
    observations = None
    if normalize is not None and normalize.norm_obs:
        tensors["normalize.obs_mean"] = torch.as_tensor(normalize.obs_rms.mean, dtype=torch.float64)
        tensors["normalize.obs_var"] = torch.as_tensor(normalize.obs_rms.var, dtype=torch.float64)
        observations = {"clip_obs": float(normalize.clip_obs), "epsilon": float(normalize.epsilon)}
    policy = model.policy
    meta = {
        "format": FORMAT,
        "policy": type(policy).__name__,
        "n_costs": int(getattr(policy, "n_costs", 0)),
        "net_arch": policy.net_arch,
        "observation_space": _space_json(model.observation_space),
        "action_space": _space_json(model.action_space),
        "num_timesteps": int(model.num_timesteps),
        "cost_names": list(getattr(model, "cost_names", [])),
        "normalize": observations,
        "tensors": {k: list(v.shape) for k, v in tensors.items()},
    }
    save_file(tensors, str(folder / WEIGHTS))
    (folder / SIDECAR).write_text(json.dumps(meta, indent=2))
    return folder / WEIGHTS


def load_agent(folder: str | Path) -> Agent:
    """The agent of a run folder (``predict(obs, deterministic=True)`` on raw observations);
    :class:`AgentCheckpointError` for anything but a well-formed, pickle-free checkpoint."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.sac.policies import SACPolicy

    from neupro_gym.agents.policy import CostActorCriticPolicy

    folder = Path(folder)
    if not (folder / SIDECAR).is_file():
        if (folder / PICKLED).exists():
            raise AgentCheckpointError(
                f"{folder}: only a {PICKLED}, which SB3 deserialises with cloudpickle (it can run "
                f"code); neupro-gym never opens one: train the run again to get {WEIGHTS}"
            )
        raise AgentCheckpointError(f"{folder}: no {SIDECAR} (is it a finished run?)")
    try:
        meta = json.loads((folder / SIDECAR).read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise AgentCheckpointError(f"{folder / SIDECAR}: not valid JSON ({error})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise AgentCheckpointError(f"{folder / SIDECAR}: not a neupro-gym agent ({FORMAT!r})")
    try:
        observation = _space(meta["observation_space"])
        action = _space(meta["action_space"])
        policies = {"ActorCriticPolicy": ActorCriticPolicy, "SACPolicy": SACPolicy}
        policies["CostActorCriticPolicy"] = CostActorCriticPolicy
        kind = policies[meta["policy"]]
        extra = {"n_costs": int(meta["n_costs"])} if kind is CostActorCriticPolicy else {}
        policy = kind(observation, action, lambda _: 0.0, net_arch=meta["net_arch"], **extra)
    except (KeyError, TypeError, ValueError) as error:
        raise AgentCheckpointError(f"{folder / SIDECAR}: bad field ({error})") from None
    try:
        tensors = load_file(str(folder / WEIGHTS))
    except (SafetensorError, OSError, ValueError) as error:
        raise AgentCheckpointError(f"{folder / WEIGHTS}: corrupt or missing ({error})") from None
    own = {k.removeprefix("policy."): v for k, v in tensors.items() if k.startswith("policy.")}
    expected = policy.state_dict()
    if meta.get("acting_only"):  # an exported agent: the actor's tensors only
        expected = {k: v for k, v in expected.items() if _acts(meta["policy"], k)}
    wrong = sorted(
        k
        for k in expected.keys() | own.keys()
        if k not in own or k not in expected or own[k].shape != expected[k].shape
    )
    if wrong:
        listed = ", ".join(wrong[:5])
        raise AgentCheckpointError(f"{folder / WEIGHTS}: tensors do not fit: {listed}")
    policy.load_state_dict(own, strict=not meta.get("acting_only"))
    policy.set_training_mode(False)
    multipliers = {
        k.removeprefix("lagrange."): v for k, v in tensors.items() if k.startswith("lagrange.")
    }
    agent = Agent(policy, multipliers)
    stats = meta.get("normalize")
    if stats is not None:
        shape = observation.shape
        try:
            agent.obs_mean = tensors["normalize.obs_mean"].numpy()
            agent.obs_var = tensors["normalize.obs_var"].numpy()
            agent.clip_obs, agent.epsilon = float(stats["clip_obs"]), float(stats["epsilon"])
        except (KeyError, TypeError, ValueError) as error:
            raise AgentCheckpointError(f"{folder}: bad normalisation ({error})") from None
        if agent.obs_mean.shape != shape or agent.obs_var.shape != shape:
            raise AgentCheckpointError(f"{folder / WEIGHTS}: normalisation of another shape")
    return agent


def export_agent(run_dir: str | Path, out: str | Path) -> Path:
    """Copy a run's agent into ``out`` with only what acting needs (SAC: the actor, none of its
    critics; PPO's small value heads stay), a fraction of the size for sharing. Returns the
    weights' path; :func:`load_agent` reads the copy as it reads the run.

    >>> export_agent("runs/sac-lag", "shared/sac-lag")  # doctest: +SKIP
    """
    from safetensors.torch import load_file, save_file

    load_agent(run_dir)  # refuse to copy anything that would not load
    run_dir, out = Path(run_dir), Path(out)
    meta = json.loads((run_dir / SIDECAR).read_text())
    tensors = {
        key: value
        for key, value in load_file(str(run_dir / WEIGHTS)).items()
        if not key.startswith(("policy.", "cost_critic."))
        or (key.startswith("policy.") and _acts(meta["policy"], key.removeprefix("policy.")))
    }
    out.mkdir(parents=True, exist_ok=True)
    save_file(tensors, str(out / WEIGHTS))
    meta.update(acting_only=True, tensors={k: list(v.shape) for k, v in tensors.items()})
    (out / SIDECAR).write_text(json.dumps(meta, indent=2))
    return out / WEIGHTS


def _acts(policy: str, key: str) -> bool:
    """Whether a policy's state-dict entry is needed to act (SAC's critics are not)."""
    return policy != "SACPolicy" or key.startswith("actor.")


def _space_json(space) -> dict[str, Any]:
    if isinstance(space, spaces.Box):
        return {"type": "Box", "low": space.low.tolist(), "high": space.high.tolist(),
                "dtype": str(space.dtype)}  # fmt: skip
    if isinstance(space, spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n)}
    raise ValueError(f"cannot record a {type(space).__name__} space")


def _space(data: dict[str, Any]):
    if data.get("type") == "Box":
        if data.get("dtype") not in ("float32", "float64"):
            raise ValueError(f"a Box of dtype {data.get('dtype')!r}")
        low = np.asarray(data["low"], dtype=data["dtype"])
        high = np.asarray(data["high"], dtype=data["dtype"])
        if low.shape != high.shape or low.ndim != 1 or low.size > 100_000:
            raise ValueError("observation or action bounds of another shape")
        return spaces.Box(low, high, dtype=np.dtype(data["dtype"]))
    if data.get("type") == "Discrete":
        return spaces.Discrete(int(data["n"]))
    raise ValueError(f"unknown space {data.get('type')!r}")
