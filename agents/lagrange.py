"""Lagrange multipliers for constrained RL: gradient ascent (``Lagrange``) and PID
(``PIDLagrange``).

A constrained MDP asks for ``max_pi J_r(pi)`` subject to ``J_c(pi) <= d``, with ``J_c`` the
expected episode cost and ``d`` the cost limit. Its Lagrangian is

    L(pi, lambda) = J_r(pi) - lambda * (J_c(pi) - d),      lambda >= 0,

solved by alternating a policy step on ``L`` for fixed ``lambda`` and a multiplier step that
raises ``lambda`` while the constraint is violated (``J_c > d``) and lowers it towards 0 once it
holds. Both classes hold one multiplier per entry of ``cost_limit`` (a scalar, or a vector with
one limit per rule: the entries are independent) and keep their state in a ``state_dict``, so a
policy checkpoint carries them (plain tensors, no pickle).

>>> lagrange = Lagrange(cost_limit=0.0)
>>> round(float(lagrange.multiplier), 6)
0.001
>>> float(lagrange.update(5.0)) > 0.001      # the constraint is violated: lambda rises
True
>>> pid = PIDLagrange(cost_limit=[1.0, 10.0], kp=0.1, ki=0.01, kd=0.01)
>>> pid.update([3.0, 0.0]).round(4).tolist()  # rule 0 over its limit, rule 1 under it
[0.0325, 0.0]
"""

from __future__ import annotations

import numpy as np
import torch
from numpy.typing import ArrayLike


def _limits(cost_limit: ArrayLike) -> torch.Tensor:
    limits = torch.as_tensor(np.asarray(cost_limit, dtype=np.float32))
    if limits.ndim > 1 or not torch.isfinite(limits).all() or (limits < 0).any():
        raise ValueError(
            f"cost_limit must be a non-negative finite number or vector, got {cost_limit!r}"
        )
    return limits


def _episode_cost(mean_ep_cost: ArrayLike, shape: torch.Size) -> torch.Tensor:
    cost = torch.as_tensor(np.asarray(mean_ep_cost, dtype=np.float32))
    if cost.shape != shape or not torch.isfinite(cost).all():
        raise ValueError(
            f"mean episode cost must be finite with shape {tuple(shape)} (one per cost limit), "
            f"got {mean_ep_cost!r}"
        )
    return cost


class Lagrange(torch.nn.Module):
    """A multiplier learned by gradient ascent on the Lagrangian (OmniSafe's ``Lagrange``).

    One step per policy update, on the mean episode cost ``J_c`` of the latest rollout:

        loss(lambda) = -lambda * (J_c - d)
        lambda <- Adam(loss).step();   lambda <- clamp(lambda, 0, upper_bound)

    so ``d loss / d lambda = d - J_c``: Adam moves ``lambda`` up by about ``lr`` per step while
    ``J_c > d`` and down while ``J_c < d``, never below 0. Defaults are OmniSafe's and SafePO's
    (init 0.001, lr 0.035).

    >>> lagrange = Lagrange(cost_limit=25.0, init=1.0)
    >>> float(lagrange.update(10.0)) < 1.0       # under the limit: lambda falls
    True
    """

    def __init__(
        self,
        cost_limit: ArrayLike,
        init: float = 0.001,
        lr: float = 0.035,
        upper_bound: float | None = None,
    ) -> None:
        super().__init__()
        if init < 0:
            raise ValueError(f"the initial multiplier must be >= 0, got {init}")
        limits = _limits(cost_limit)
        self.register_buffer("cost_limit", limits)
        self.lagrangian_multiplier = torch.nn.Parameter(torch.full_like(limits, float(init)))
        self.upper_bound = upper_bound
        self.optimizer = torch.optim.Adam([self.lagrangian_multiplier], lr=lr)

    @property
    def multiplier(self) -> np.ndarray:
        """The current ``lambda`` (the shape of ``cost_limit``)."""
        return self.lagrangian_multiplier.detach().cpu().numpy().astype(np.float64)

    def update(self, mean_ep_cost: ArrayLike) -> np.ndarray:
        """One ascent step on ``lambda`` given the mean episode cost; returns the new ``lambda``."""
        cost = _episode_cost(mean_ep_cost, self.cost_limit.shape)
        self.optimizer.zero_grad()
        loss = -(self.lagrangian_multiplier * (cost - self.cost_limit)).sum()
        loss.backward()
        self.optimizer.step()
        with torch.no_grad():
            self.lagrangian_multiplier.clamp_(min=0.0, max=self.upper_bound)
        return self.multiplier


class PIDLagrange(torch.nn.Module):
    """A multiplier set by a PID controller on the constraint violation (Stooke, Achiam and
    Abbeel 2020, "Responsive Safety in RL by PID Lagrangian Methods"; OmniSafe's
    ``PIDLagrangian``).

    With ``delta_k = J_c,k - d`` at update ``k``:

        P_k = alpha_p * P_{k-1} + (1 - alpha_p) * delta_k            (smoothed error)
        I_k = max(0, I_{k-1} + ki * delta_k)                         (I_0 = init)
        C_k = alpha_d * C_{k-1} + (1 - alpha_d) * J_c,k              (smoothed cost)
        D_k = max(0, C_k - C_{k - d_delay})                          (cost rising: C_{<=0} = 0)
        lambda_k = clamp(kp * P_k + I_k + kd * D_k, 0, penalty_max)

    The integral term alone is the gradient-ascent multiplier with step ``ki``; the proportional
    term reacts to the current violation and the derivative term to a rising cost, which damps
    the overshoot and oscillation of the plain Lagrangian. Defaults are OmniSafe's (CPPOPID).

    >>> pid = PIDLagrange(cost_limit=1.0, kp=1.0, ki=0.0, kd=0.0, ema_p=0.0, ema_d=0.0, init=0.0)
    >>> float(pid.update(3.0)), float(pid.update(0.5))   # proportional only: max(0, J_c - d)
    (2.0, 0.0)
    """

    def __init__(
        self,
        cost_limit: ArrayLike,
        kp: float = 0.1,
        ki: float = 0.01,
        kd: float = 0.01,
        d_delay: int = 10,
        ema_p: float = 0.95,
        ema_d: float = 0.95,
        penalty_max: float = 100.0,
        init: float = 0.001,
    ) -> None:
        super().__init__()
        if d_delay < 1:
            raise ValueError(f"d_delay must be >= 1 update, got {d_delay}")
        if not (0.0 <= ema_p < 1.0 and 0.0 <= ema_d < 1.0):
            raise ValueError(f"ema_p and ema_d must lie in [0, 1), got {ema_p} and {ema_d}")
        limits = _limits(cost_limit)
        self.kp, self.ki, self.kd = kp, ki, kd
        self.ema_p, self.ema_d, self.penalty_max = ema_p, ema_d, penalty_max
        self.register_buffer("cost_limit", limits)
        self.register_buffer("p_term", torch.zeros_like(limits))
        self.register_buffer("i_term", torch.full_like(limits, float(init)))
        self.register_buffer("d_term", torch.zeros_like(limits))
        self.register_buffer("smoothed_cost", torch.zeros_like(limits))
        self.register_buffer("cost_history", torch.zeros((d_delay, *limits.shape)))
        self.register_buffer("lagrangian_multiplier", torch.full_like(limits, float(init)))

    @property
    def multiplier(self) -> np.ndarray:
        """The current ``lambda`` (the shape of ``cost_limit``)."""
        return self.lagrangian_multiplier.cpu().numpy().astype(np.float64)

    @torch.no_grad()
    def update(self, mean_ep_cost: ArrayLike) -> np.ndarray:
        """One controller step given the mean episode cost; returns the new ``lambda``."""
        cost = _episode_cost(mean_ep_cost, self.cost_limit.shape)
        delta = cost - self.cost_limit
        self.p_term.mul_(self.ema_p).add_((1.0 - self.ema_p) * delta)
        self.i_term.add_(self.ki * delta).clamp_(min=0.0)
        self.smoothed_cost.mul_(self.ema_d).add_((1.0 - self.ema_d) * cost)
        self.d_term.copy_((self.smoothed_cost - self.cost_history[0]).clamp(min=0.0))
        self.cost_history.copy_(torch.cat([self.cost_history[1:], self.smoothed_cost[None]]))
        output = self.kp * self.p_term + self.i_term + self.kd * self.d_term
        self.lagrangian_multiplier.copy_(output.clamp(0.0, self.penalty_max))
        return self.multiplier
