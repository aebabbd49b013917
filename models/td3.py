"""TD3 (Fujimoto et al. 2018) for the shared local-planner policy, after the paper's Algorithm 1.

Read top to bottom, as in CleanRL's td3_continuous_action.py:
  1. random exploration (Algorithm 1, the E steps): every robot takes uniform random actions into D_env;
  2. demonstrations (a speed-up): the classical planner drives every robot for `demo_steps`, flagged `demo`;
  3. warm start (a speed-up): `bc_updates` supervised actor steps on the demonstrations, then `critic_warmup`
     critic-only TD3 steps so the critic knows the warm-started actor before the actor follows it;
  4. learning (the N epochs x R steps): every robot acts from the shared actor plus Gaussian noise, all of
     them fill one buffer, and each vector step runs `updates_per_step` (P) TD3 updates: twin critics, target
     policy smoothing, actor and target updates every `policy_frequency` critic updates. The actor loss
     carries a behaviour-cloning term on the demonstration samples only (TD3+BC, Fujimoto & Gu 2021); as the
     buffer fills with the policy's own data that term fades by itself.
A run lives in runs/<name>__seed<seed>__<time>/: config.toml, metrics.csv, curves.png, checkpoint.pt,
buffer.npz, and snapshots/step<t>.pt (the actor at every periodic evaluation). `resume` reloads networks,
optimisers, buffer and counters; the environment restarts with fresh episodes seeded from (seed, step).
"""

from __future__ import annotations

import copy
import csv
import json
import logging
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from models.buffer import ReplayBuffer
from models.env import EnvConfig, FollowEnv, command_to_action
from models.export import git_commit
from models.networks import Actor, Critic, NetworkConfig
from msgs.config import load_toml, param
from onboard.observation import ObservationSpec
from sim_hil.local_eval import ClassicalPlanner, RobotViews, evaluate_local

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrainConfig:
    name: str = param("td3", "run name prefix")
    seed: int = param(1, "seeds the environment, the networks and the buffer", lo=0)
    total_steps: int = param(15000, "vector steps in all (each is one step of every robot)", lo=1)
    random_steps: int = param(100, "E: vector steps of uniform random actions first (Algorithm 1)", lo=0)
    demo_steps: int = param(1000, "vector steps driven by the classical planner (demonstrations)", lo=0)
    bc_updates: int = param(3000, "supervised actor steps on the demonstrations (warm start)", lo=0)
    critic_warmup: int = param(2000, "critic-only TD3 steps after the warm start", lo=0)
    buffer_size: int = param(400_000, "replay capacity, transitions", lo=1)
    batch_size: int = param(128, "transitions per update", lo=1)
    gamma: float = param(0.99, "discount", lo=0.0, hi=1.0)
    tau: float = param(0.005, "target network soft-update rate", lo=0.0, hi=1.0)
    lr_actor: float = param(3e-4, "actor learning rate (Adam)", lo=0.0)
    lr_critic: float = param(1e-3, "critic learning rate (Adam)", lo=0.0)
    exploration_noise: float = param(0.1, "std of the Gaussian added to actions while acting", lo=0.0)
    policy_noise: float = param(0.2, "std of the target policy smoothing noise", lo=0.0)
    noise_clip: float = param(0.5, "the smoothing noise is clipped to +-this", lo=0.0)
    policy_frequency: int = param(2, "critic updates per actor (and target) update", lo=1)
    updates_per_step: int = param(2, "P: TD3 updates per vector step", lo=0)
    bc_weight: float = param(1.0, "weight of the behaviour-cloning term on demonstration samples", lo=0.0)
    eval_every: int = param(2500, "vector steps between evaluations on held-out seeds (0: never)", lo=0)
    eval_episodes: int = param(10, "episodes per local scene in each evaluation", lo=1)
    eval_seed: int = param(900_000, "world seed of the periodic evaluation (never used for training)", lo=0)
    checkpoint_every: int = param(1000, "vector steps between checkpoints", lo=1)
    log_every: int = param(100, "vector steps between metrics rows", lo=1)
    threads: int = param(1, "torch CPU threads", lo=1, hi=64)
    env: EnvConfig = param(EnvConfig(), "the training environment")
    network: NetworkConfig = param(NetworkConfig(), "layer widths")


def load_config(path: str | Path) -> TrainConfig:
    return load_toml(TrainConfig, path)


def to_tensors(obs: dict[str, np.ndarray]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    return tuple(torch.as_tensor(obs[k], dtype=torch.float32) for k in ("maps", "goals", "velocity"))


class TorchPlanner:
    """A torch actor as a `sim_hil.local_eval.LocalPlanner` (evaluation during training)."""

    def __init__(self, actor: Actor) -> None:
        self.actor = actor

    @torch.no_grad()
    def act(self, views: RobotViews) -> np.ndarray:
        return self.actor.command(self.actor(*to_tensors(views.obs))).numpy().astype(np.float64)


class Agent:
    """Actor, twin critics, their targets and optimisers: the whole learner state."""

    PARTS = ("actor", "qf1", "qf2", "actor_target", "qf1_target", "qf2_target", "actor_opt", "q_opt")

    def __init__(self, cfg: TrainConfig, spec: ObservationSpec) -> None:
        torch.manual_seed(cfg.seed)
        self.actor = Actor(spec, cfg.network)
        self.qf1, self.qf2 = Critic(spec, cfg.network), Critic(spec, cfg.network)
        self.actor_target = copy.deepcopy(self.actor)
        self.qf1_target, self.qf2_target = copy.deepcopy(self.qf1), copy.deepcopy(self.qf2)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr_actor)
        self.q_opt = torch.optim.Adam([*self.qf1.parameters(), *self.qf2.parameters()], lr=cfg.lr_critic)
        self.n_updates = 0

    def state_dict(self) -> dict:
        return {k: getattr(self, k).state_dict() for k in self.PARTS}

    def load_state_dict(self, state: dict) -> None:
        for k, v in state.items():
            getattr(self, k).load_state_dict(v)


def soft_update(net: torch.nn.Module, target: torch.nn.Module, tau: float) -> None:
    with torch.no_grad():
        for p, tp in zip(net.parameters(), target.parameters(), strict=True):
            tp.mul_(1.0 - tau).add_(tau * p)


def td3_update(agent: Agent, batch: dict[str, np.ndarray], cfg: TrainConfig,
               critic_only: bool = False) -> dict:
    """One TD3 step: critic regression to the clipped double-Q target; every `policy_frequency` steps the
    actor and the targets. Returns the losses (actor ones only when it updated)."""
    t = {k: torch.as_tensor(v) for k, v in batch.items()}
    s = (t["maps"], t["goals"], t["velocity"])
    s2 = (t["next_maps"], t["next_goals"], t["next_velocity"])
    with torch.no_grad():
        noise = (torch.randn_like(t["actions"]) * cfg.policy_noise).clamp(-cfg.noise_clip, cfg.noise_clip)
        a2 = (agent.actor_target(*s2) + noise).clamp(-1.0, 1.0)  # target policy smoothing
        q2 = torch.min(agent.qf1_target(*s2, a2), agent.qf2_target(*s2, a2))  # clipped double Q
        y = t["rewards"] + (1.0 - t["terminated"]) * cfg.gamma * q2  # truncation is not termination
    q1_pred, q2_pred = agent.qf1(*s, t["actions"]), agent.qf2(*s, t["actions"])
    qf1_loss, qf2_loss = F.mse_loss(q1_pred, y), F.mse_loss(q2_pred, y)
    agent.q_opt.zero_grad()
    (qf1_loss + qf2_loss).backward()
    agent.q_opt.step()
    agent.n_updates += 1
    out = {"losses/qf1": qf1_loss.item(), "losses/qf2": qf2_loss.item(),
           "losses/qf1_value": q1_pred.mean().item()}
    if agent.n_updates % cfg.policy_frequency == 0:
        if not critic_only:
            pi = agent.actor(*s)
            q = agent.qf1(*s, pi)
            # TD3+BC: the Q term normalised by its scale: bc_weight means the same whatever the reward scale
            q_term = -q.mean() / q.abs().mean().detach().clamp_min(1e-6)
            bc = (t["demo"] * ((pi - t["actions"]) ** 2).sum(dim=1)).mean()
            actor_loss = q_term + cfg.bc_weight * bc
            agent.actor_opt.zero_grad()
            actor_loss.backward()
            agent.actor_opt.step()
            soft_update(agent.actor, agent.actor_target, cfg.tau)
            out.update({"losses/actor": actor_loss.item(), "losses/bc": bc.item()})
        soft_update(agent.qf1, agent.qf1_target, cfg.tau)
        soft_update(agent.qf2, agent.qf2_target, cfg.tau)
    return out


def behaviour_cloning(agent: Agent, buffer: ReplayBuffer, cfg: TrainConfig) -> list[float]:
    """Warm start: regress the actor onto the demonstrated actions (demo samples only)."""
    losses = []
    demo_idx = np.nonzero(buffer.demo[:buffer.size] > 0.5)[0]
    if not len(demo_idx):
        return losses
    for _ in range(cfg.bc_updates):
        i = buffer.rng.choice(demo_idx, cfg.batch_size)
        maps = torch.as_tensor(buffer._unpack(buffer.maps[i]))
        pi = agent.actor(maps, torch.as_tensor(buffer.goals[i]), torch.as_tensor(buffer.velocity[i]))
        loss = F.mse_loss(pi, torch.as_tensor(buffer.actions[i]))
        agent.actor_opt.zero_grad()
        loss.backward()
        agent.actor_opt.step()
        losses.append(loss.item())
    agent.actor_target.load_state_dict(agent.actor.state_dict())
    return losses


@dataclass
class Run:
    """Where a run writes; `t` counts vector steps done, `wall_s` training seconds over all sessions."""

    dir: Path
    cfg: TrainConfig
    t: int = 0
    wall_s: float = 0.0
    warm_started: bool = False
    last_eval: dict | None = None
    commit: str = "unknown"  # the code the run started on (git HEAD, +dirty with uncommitted models/ changes)

    @property
    def checkpoint(self) -> Path:
        return self.dir / "checkpoint.pt"


def new_run(cfg: TrainConfig, config_text: str, runs_root: Path = Path("runs")) -> Run:
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    d = runs_root / f"{cfg.name}__seed{cfg.seed}__{stamp}"
    d.mkdir(parents=True, exist_ok=False)
    (d / "config.toml").write_text(config_text)
    (d / "config.json").write_text(json.dumps(asdict(cfg), indent=1, default=str))
    commit = git_commit()
    (d / "commit.txt").write_text(commit + "\n")
    return Run(d, cfg, commit=commit)


def save_checkpoint(run: Run, agent: Agent, buffer: ReplayBuffer) -> None:
    tmp = run.checkpoint.with_suffix(".tmp")
    torch.save({"agent": agent.state_dict(), "n_updates": agent.n_updates, "t": run.t, "wall_s": run.wall_s,
                "training_commit": run.commit,
                "warm_started": run.warm_started, "last_eval": run.last_eval, "config": asdict(run.cfg),
                "env_steps": run.t * run.cfg.env.n_worlds * run.cfg.env.n_robots,
                "torch_rng": torch.get_rng_state()}, tmp)
    buffer.save(run.dir / "buffer.tmp.npz")
    (run.dir / "buffer.tmp.npz").replace(run.dir / "buffer.npz")
    tmp.replace(run.checkpoint)


def save_snapshot(run: Run, agent: Agent) -> Path:
    """The actor at an evaluation, as snapshots/step<t>.pt (exportable like a checkpoint), so that a later
    checkpoint that evaluates worse does not erase a better one."""
    d = run.dir / "snapshots"
    d.mkdir(exist_ok=True)
    path = d / f"step{run.t:07d}.pt"
    torch.save({"agent": {"actor": agent.actor.state_dict()}, "t": run.t, "wall_s": run.wall_s,
                "training_commit": run.commit,
                "last_eval": run.last_eval, "config": asdict(run.cfg),
                "env_steps": run.t * run.cfg.env.n_worlds * run.cfg.env.n_robots}, path)
    return path


def load_run(run_dir: Path) -> tuple[Run, dict]:
    cfg = load_config(run_dir / "config.toml")
    ck = torch.load(run_dir / "checkpoint.pt", weights_only=False)
    return Run(run_dir, cfg, ck["t"], ck["wall_s"], ck["warm_started"], ck["last_eval"],
               ck.get("training_commit", "unknown")), ck


METRIC_KEYS = ("step", "env_steps", "wall_s", "phase", "charts/episode_return", "charts/arrive_rate",
               "charts/collision_rate", "charts/lost_rate", "charts/episodes", "losses/qf1", "losses/qf2",
               "losses/qf1_value", "losses/actor", "losses/bc",
               "eval/passing", "eval/crossing", "eval/random")


def _append_metrics(path: Path, row: dict) -> None:
    new = not path.exists()
    with path.open("a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=METRIC_KEYS)
        if new:
            w.writeheader()
        w.writerow({k: row.get(k, "") for k in METRIC_KEYS})


def _truncate_metrics(path: Path, t: int) -> None:
    """On resume: drop the rows written after the checkpoint being resumed."""
    if not path.exists():
        return
    with path.open() as f:
        rows = [r for r in csv.DictReader(f) if int(r["step"]) <= t]
    path.unlink()
    for r in rows:
        _append_metrics(path, r)


def plot_curves(metrics_csv: Path, out_png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with metrics_csv.open() as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return

    def series(key):
        pts = [(int(r["env_steps"]), float(r[key])) for r in rows if r.get(key) not in ("", None)]
        return [p[0] for p in pts], [p[1] for p in pts]

    fig, axes = plt.subplots(2, 2, figsize=(10, 7))
    panels = [("episode return", ["charts/episode_return"]),
              ("episode outcome rates", ["charts/arrive_rate", "charts/collision_rate", "charts/lost_rate"]),
              ("losses", ["losses/qf1", "losses/bc"]),
              ("held-out evaluation: success rate", ["eval/passing", "eval/crossing", "eval/random"])]
    for ax, (title, keys) in zip(axes.ravel(), panels, strict=True):
        for k in keys:
            x, y = series(k)
            if x:
                ax.plot(x, y, marker="." if k.startswith("eval") else None, label=k.split("/")[1])
        ax.set_title(title)
        ax.set_xlabel("environment steps (robot transitions)")
        ax.grid(alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=8)
    axes[1, 0].set_yscale("symlog")
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)


def train(run: Run, checkpoint: dict | None = None, show_progress: bool = True) -> Run:
    """Run (or continue) the training in `run` until cfg.total_steps vector steps."""
    cfg = run.cfg
    torch.set_num_threads(cfg.threads)
    spec = ObservationSpec()
    env = FollowEnv(cfg.env, spec, seed=cfg.seed * 1_000_003 + run.t)  # a resumed run gets fresh episodes
    agent = Agent(cfg, spec)
    buffer = ReplayBuffer(cfg.buffer_size, env.single_observation_space["maps"].shape,
                          env.single_observation_space["goals"].shape, seed=cfg.seed)
    if checkpoint is not None:
        agent.load_state_dict(checkpoint["agent"])
        agent.n_updates = checkpoint["n_updates"]
        torch.set_rng_state(checkpoint["torch_rng"])
        buffer.load(run.dir / "buffer.npz")
        _truncate_metrics(run.dir / "metrics.csv", run.t)
    expert = ClassicalPlanner()
    rng = np.random.default_rng(cfg.seed + run.t)
    obs, _ = env.reset()
    n = env.num_envs
    started = time.perf_counter() - run.wall_s
    window: dict[str, list] = {}
    episodes = {"return": [], "arrived": 0, "collided": 0, "lost": 0, "count": 0}
    bar = tqdm(total=cfg.total_steps, initial=run.t, disable=not show_progress, desc="train", unit="step",
               smoothing=0.05)

    def phase_of(t: int) -> str:
        if t < cfg.random_steps:
            return "random"
        if t < cfg.random_steps + cfg.demo_steps:
            return "demo"
        return "td3"

    while run.t < cfg.total_steps:
        phase = phase_of(run.t)
        if phase == "td3" and not run.warm_started:
            bar.set_description("warm start")
            bc = behaviour_cloning(agent, buffer, cfg)
            for _ in range(cfg.critic_warmup if buffer.size >= cfg.batch_size else 0):
                td3_update(agent, buffer.sample(cfg.batch_size), cfg, critic_only=True)
            run.warm_started = True
            if bc:
                window.setdefault("losses/bc", []).append(float(np.mean(bc[-100:])))
            bar.set_description("train")

        if phase == "random":
            actions = rng.uniform(-1.0, 1.0, (n, 2)).astype(np.float32)
        elif phase == "demo":
            actions = command_to_action(expert.act(env.views), spec).astype(np.float32)
        else:
            with torch.no_grad():
                actions = agent.actor(*to_tensors(obs)).numpy()
            actions = np.clip(actions + rng.normal(0.0, cfg.exploration_noise, actions.shape), -1.0, 1.0)
            actions = actions.astype(np.float32)

        next_obs, rewards, terminated, truncated, infos = env.step(actions)
        buffer.add(obs, actions, rewards, infos["final_obs"], terminated, demo=phase == "demo")
        obs = next_obs
        done = infos["_final_obs"]
        episodes["return"] += list(infos["episode_return"][done])
        episodes["count"] += int(done.sum())
        for k in ("arrived", "collided", "lost"):
            episodes[k] += int(infos[k].sum())

        if phase == "td3" and buffer.size >= cfg.batch_size:
            for _ in range(cfg.updates_per_step):
                for k, v in td3_update(agent, buffer.sample(cfg.batch_size), cfg).items():
                    window.setdefault(k, []).append(v)
        run.t += 1
        bar.update(1)
        run.wall_s = time.perf_counter() - started

        if run.t % cfg.log_every == 0 or run.t == cfg.total_steps:
            row = {"step": run.t, "env_steps": run.t * n, "wall_s": round(run.wall_s, 1), "phase": phase}
            if episodes["count"]:
                row.update({"charts/episode_return": float(np.mean(episodes["return"])),
                            "charts/arrive_rate": episodes["arrived"] / episodes["count"],
                            "charts/collision_rate": episodes["collided"] / episodes["count"],
                            "charts/lost_rate": episodes["lost"] / episodes["count"],
                            "charts/episodes": episodes["count"]})
            row.update({k: float(np.mean(v)) for k, v in window.items() if v})
            if cfg.eval_every and phase == "td3" and run.t % cfg.eval_every == 0:
                bar.set_description("evaluate")
                run.last_eval = {"step": run.t, "episodes": cfg.eval_episodes, "seed": cfg.eval_seed,
                                 "scenes": evaluate_local(TorchPlanner(agent.actor), cfg.eval_episodes,
                                                          cfg.eval_seed, spec)}
                row.update({f"eval/{k}": v["success_rate"] for k, v in run.last_eval["scenes"].items()})
                save_snapshot(run, agent)
                bar.set_description("train")
            _append_metrics(run.dir / "metrics.csv", row)
            bar.set_postfix(ret=f"{row.get('charts/episode_return', math.nan):.2f}",
                            arrive=f"{row.get('charts/arrive_rate', math.nan):.2f}",
                            coll=f"{row.get('charts/collision_rate', math.nan):.2f}")
            log.info("step=%d %s", run.t, " ".join(f"{k}={v}" for k, v in row.items()))
            window = {}
            episodes = {"return": [], "arrived": 0, "collided": 0, "lost": 0, "count": 0}
        if run.t % cfg.checkpoint_every == 0 or run.t == cfg.total_steps:
            save_checkpoint(run, agent, buffer)
            plot_curves(run.dir / "metrics.csv", run.dir / "curves.png")
    bar.close()
    return run
