"""A CleanRL-style PPO loop (after CleanRL's ``ppo.py``) on nearmiss's native vector env.

    pip install ./python torch
    python python/examples/cleanrl_ppo.py --scenario cross-traffic --total-timesteps 200000

All copies step in Rust in one call (``gymnasium.make_vec(..., vectorization_mode=
"vector_entry_point")``). The vector env resets finished copies in the same step
(``AutoresetMode.SAME_STEP``), which is what this loop's ``next_done`` bookkeeping expects; a
truncated episode's final observation (``infos["final_obs"]``) bootstraps its last reward.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import gymnasium
import numpy as np
import torch
import torch.nn as nn
from torch.distributions.categorical import Categorical

import nearmiss


@dataclass
class Args:
    scenario: str = "cross-traffic"
    seed: int = 1
    total_timesteps: int = 200_000
    learning_rate: float = 2.5e-4
    num_envs: int = 64
    num_steps: int = 64
    anneal_lr: bool = True
    gamma: float = 0.99
    gae_lambda: float = 0.95
    num_minibatches: int = 4
    update_epochs: int = 4
    clip_coef: float = 0.2
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5


def layer_init(layer: nn.Linear, std: float = np.sqrt(2), bias_const: float = 0.0) -> nn.Linear:
    torch.nn.init.orthogonal_(layer.weight, std)
    torch.nn.init.constant_(layer.bias, bias_const)
    return layer


class Agent(nn.Module):
    def __init__(self, obs_dim: int, n_actions: int, obs_scale: np.ndarray) -> None:
        super().__init__()
        # The observation's bounds give a fixed scale (positions in metres reach ~100).
        self.register_buffer("scale", torch.as_tensor(obs_scale, dtype=torch.float32))
        self.critic = nn.Sequential(
            layer_init(nn.Linear(obs_dim, 64)),
            nn.Tanh(),
            layer_init(nn.Linear(64, 64)),
            nn.Tanh(),
            layer_init(nn.Linear(64, 1), std=1.0),
        )
        self.actor = nn.Sequential(
            layer_init(nn.Linear(obs_dim, 64)),
            nn.Tanh(),
            layer_init(nn.Linear(64, 64)),
            nn.Tanh(),
            layer_init(nn.Linear(64, n_actions), std=0.01),
        )

    def get_value(self, x: torch.Tensor) -> torch.Tensor:
        return self.critic(x / self.scale)

    def get_action_and_value(self, x: torch.Tensor, action: torch.Tensor | None = None):
        logits = self.actor(x / self.scale)
        probs = Categorical(logits=logits)
        if action is None:
            action = probs.sample()
        return action, probs.log_prob(action), probs.entropy(), self.critic(x / self.scale)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    for name, default in vars(Args()).items():
        kind = (
            (lambda s: s.lower() in ("1", "true", "yes"))
            if isinstance(default, bool)
            else type(default)
        )
        ap.add_argument(f"--{name.replace('_', '-')}", type=kind, default=default)
    args = Args(**vars(ap.parse_args()))
    batch_size = args.num_envs * args.num_steps
    minibatch_size = batch_size // args.num_minibatches
    num_iterations = args.total_timesteps // batch_size

    torch.manual_seed(args.seed)
    torch.set_num_threads(1)
    envs = gymnasium.make_vec(
        nearmiss.env_id(args.scenario, high_level=True),
        num_envs=args.num_envs,
        vectorization_mode="vector_entry_point",
    )
    obs_space, n_actions = envs.single_observation_space, envs.single_action_space.n
    scale = np.maximum(np.abs(obs_space.low), np.abs(obs_space.high))
    agent = Agent(obs_space.shape[0], n_actions, scale)
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)

    obs = torch.zeros((args.num_steps, args.num_envs) + obs_space.shape)
    actions = torch.zeros((args.num_steps, args.num_envs), dtype=torch.long)
    logprobs = torch.zeros((args.num_steps, args.num_envs))
    rewards = torch.zeros((args.num_steps, args.num_envs))
    dones = torch.zeros((args.num_steps, args.num_envs))
    values = torch.zeros((args.num_steps, args.num_envs))

    global_step, start = 0, time.time()
    next_obs, _ = envs.reset(seed=args.seed)
    next_obs, next_done = torch.as_tensor(next_obs), torch.zeros(args.num_envs)
    ep_returns, ep_collisions = np.zeros(args.num_envs), []
    recent_returns: list[float] = []

    for iteration in range(1, num_iterations + 1):
        if args.anneal_lr:
            optimizer.param_groups[0]["lr"] = (
                1.0 - (iteration - 1.0) / num_iterations
            ) * args.learning_rate
        for step in range(args.num_steps):
            global_step += args.num_envs
            obs[step], dones[step] = next_obs, next_done
            with torch.no_grad():
                action, logprob, _, value = agent.get_action_and_value(next_obs)
            values[step], actions[step], logprobs[step] = value.flatten(), action, logprob
            o, reward, term, trunc, infos = envs.step(action.numpy())
            ep_returns += reward
            if "final_obs" in infos:
                ended = infos["_final_obs"]
                # Bootstrap truncated episodes from their final observation (same-step reset).
                cut = ended & trunc
                if cut.any():
                    final = torch.as_tensor(np.stack(infos["final_obs"][cut]))
                    with torch.no_grad():
                        reward[cut] += args.gamma * agent.get_value(final).flatten().numpy()
                fi = infos["final_info"]
                for i in np.flatnonzero(ended):
                    recent_returns.append(ep_returns[i])
                    if fi["setting"][i] == "difficult":
                        ep_collisions.append(bool(fi["collision"][i]))
                    ep_returns[i] = 0.0
            rewards[step] = torch.as_tensor(reward, dtype=torch.float32)
            next_obs, next_done = (
                torch.as_tensor(o),
                torch.as_tensor(term | trunc, dtype=torch.float32),
            )

        with torch.no_grad():  # generalised advantage estimation
            next_value = agent.get_value(next_obs).reshape(1, -1)
            advantages = torch.zeros_like(rewards)
            lastgaelam = 0
            for t in reversed(range(args.num_steps)):
                nextnonterminal = 1.0 - (next_done if t == args.num_steps - 1 else dones[t + 1])
                nextvalues = next_value if t == args.num_steps - 1 else values[t + 1]
                delta = rewards[t] + args.gamma * nextvalues * nextnonterminal - values[t]
                advantages[t] = lastgaelam = (
                    delta + args.gamma * args.gae_lambda * nextnonterminal * lastgaelam
                )
            returns = advantages + values

        b_obs = obs.reshape((-1,) + obs_space.shape)
        b_logprobs, b_actions = logprobs.reshape(-1), actions.reshape(-1)
        b_advantages, b_returns, b_values = (
            advantages.reshape(-1),
            returns.reshape(-1),
            values.reshape(-1),
        )
        b_inds, clipfracs = np.arange(batch_size), []
        for _ in range(args.update_epochs):
            np.random.shuffle(b_inds)
            for lo in range(0, batch_size, minibatch_size):
                mb = b_inds[lo : lo + minibatch_size]
                _, newlogprob, entropy, newvalue = agent.get_action_and_value(
                    b_obs[mb], b_actions[mb]
                )
                logratio = newlogprob - b_logprobs[mb]
                ratio = logratio.exp()
                with torch.no_grad():
                    approx_kl = ((ratio - 1) - logratio).mean()
                    clipfracs.append(((ratio - 1.0).abs() > args.clip_coef).float().mean().item())
                mb_adv = b_advantages[mb]
                mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8)
                pg_loss = torch.max(
                    -mb_adv * ratio,
                    -mb_adv * torch.clamp(ratio, 1 - args.clip_coef, 1 + args.clip_coef),
                ).mean()
                v_loss = 0.5 * ((newvalue.view(-1) - b_returns[mb]) ** 2).mean()
                loss = pg_loss - args.ent_coef * entropy.mean() + v_loss * args.vf_coef
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                optimizer.step()

        y_pred, y_true = b_values.numpy(), b_returns.numpy()
        explained_var = (
            np.nan if np.var(y_true) == 0 else 1 - np.var(y_true - y_pred) / np.var(y_true)
        )
        ret = np.mean(recent_returns[-200:]) if recent_returns else float("nan")
        col = np.mean(ep_collisions[-200:]) if ep_collisions else float("nan")
        print(
            f"iter {iteration:4d} step {global_step:8d}  return {ret:8.2f}  collisions {col:5.3f}  "
            f"pg {pg_loss.item():+.4f}  v {v_loss.item():8.3f}  ent {entropy.mean().item():.3f}  "
            f"kl {approx_kl.item():.4f}  clip {np.mean(clipfracs):.3f}  ev {explained_var:+.3f}  "
            f"SPS {int(global_step / (time.time() - start))}",
            flush=True,
        )
    envs.close()


if __name__ == "__main__":
    main()
