"""Actor and critic of the paper (Figs. 3 and 4): a 3D-CNN over the stacked obstacle maps, an LSTM over the
goal history, the own velocity, all concatenated and encoded by fully connected layers.

Small on purpose: one TD3 update runs the encoder five times (actor, two critics, their targets) and the whole
training has to fit on two CPU cores. The first convolution spans all K frames (the 3D part: it sees how an
obstacle moved between scans); the later ones work on the spatial planes it produced.

Inputs are the ONNX contract of `onboard.policy`: maps (B, 1, K, H, W), goals (B, L, 2), velocity (B, 2), all
in [0, 1]. The actor's "action" is tanh in [-1, 1]; `command` applies the action scale and bias, registered as
buffers so they travel into the exported model (second output "command": (v, w) in m/s and rad/s).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from msgs.config import param
from onboard.observation import ObservationSpec


@dataclass(frozen=True)
class NetworkConfig:
    """Layer widths shared by actor and critic."""

    conv1: int = param(8, "channels of the 3D convolution over the K frames", lo=1, hi=256)
    conv2: int = param(16, "channels of the two strided 2D stages after it", lo=1, hi=256)
    map_features: int = param(96, "FC width of the map branch", lo=1, hi=4096)
    lstm_hidden: int = param(32, "LSTM state size over the goal history", lo=1, hi=1024)
    hidden: int = param(128, "width of the joint FC layers", lo=1, hi=4096)


class StateEncoder(nn.Module):
    """(maps, goals, velocity) -> one feature vector: CNN features | last LSTM state | velocity."""

    def __init__(self, spec: ObservationSpec, cfg: NetworkConfig) -> None:
        super().__init__()
        k = spec.frames
        self.conv3d = nn.Sequential(
            nn.Conv3d(1, cfg.conv1, kernel_size=(k, 5, 5), stride=(1, 2, 2), padding=(0, 2, 2)), nn.ReLU())
        self.conv2d = nn.Sequential(
            nn.Conv2d(cfg.conv1, cfg.conv2, kernel_size=3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(cfg.conv2, cfg.conv2, kernel_size=3, stride=2, padding=1), nn.ReLU(), nn.Flatten())
        with torch.no_grad():
            n_flat = self._conv(torch.zeros(1, 1, k, spec.grid_h, spec.grid_w)).shape[1]
        self.map_fc = nn.Sequential(nn.Linear(n_flat, cfg.map_features), nn.ReLU())
        self.lstm = nn.LSTM(input_size=2, hidden_size=cfg.lstm_hidden, batch_first=True)
        self.features = cfg.map_features + cfg.lstm_hidden + 2

    def _conv(self, maps: torch.Tensor) -> torch.Tensor:
        x = self.conv3d(maps)  # (B, C, 1, H/2, W/2): the time axis is folded by the K-deep kernel
        return self.conv2d(x.flatten(1, 2))

    def forward(self, maps: torch.Tensor, goals: torch.Tensor, velocity: torch.Tensor) -> torch.Tensor:
        _, (h, _) = self.lstm(goals)
        return torch.cat([self.map_fc(self._conv(maps)), h[-1], velocity], dim=1)


class Actor(nn.Module):
    def __init__(self, spec: ObservationSpec, cfg: NetworkConfig | None = None) -> None:
        super().__init__()
        cfg = cfg or NetworkConfig()
        self.encoder = StateEncoder(spec, cfg)
        self.head = nn.Sequential(nn.Linear(self.encoder.features, cfg.hidden), nn.ReLU(),
                                  nn.Linear(cfg.hidden, cfg.hidden), nn.ReLU(),
                                  nn.Linear(cfg.hidden, 2), nn.Tanh())
        low = torch.tensor([spec.v_min, spec.w_min], dtype=torch.float32)
        high = torch.tensor([spec.v_max, spec.w_max], dtype=torch.float32)
        self.register_buffer("action_scale", (high - low) / 2.0)
        self.register_buffer("action_bias", (high + low) / 2.0)

    def forward(self, maps: torch.Tensor, goals: torch.Tensor, velocity: torch.Tensor) -> torch.Tensor:
        """(B, 2) action in [-1, 1]."""
        return self.head(self.encoder(maps, goals, velocity))

    def command(self, action: torch.Tensor) -> torch.Tensor:
        """[-1, 1] -> (v, w) in the spec's ranges (the same map as `onboard.policy.action_to_command`)."""
        return action * self.action_scale + self.action_bias


class ExportedActor(nn.Module):
    """What goes into the ONNX file: outputs "action" ([-1, 1]) and "command" ((v, w), scaled)."""

    def __init__(self, actor: Actor) -> None:
        super().__init__()
        self.actor = actor

    def forward(self, maps, goals, velocity):
        a = self.actor(maps, goals, velocity)
        return a, self.actor.command(a)


class Critic(nn.Module):
    """Q(s, a) with its own encoder; the action (in [-1, 1], as the actor gives it) joins at the FC layers."""

    def __init__(self, spec: ObservationSpec, cfg: NetworkConfig | None = None) -> None:
        super().__init__()
        cfg = cfg or NetworkConfig()
        self.encoder = StateEncoder(spec, cfg)
        self.head = nn.Sequential(nn.Linear(self.encoder.features + 2, cfg.hidden), nn.ReLU(),
                                  nn.Linear(cfg.hidden, cfg.hidden), nn.ReLU(), nn.Linear(cfg.hidden, 1))

    def forward(self, maps, goals, velocity, action) -> torch.Tensor:
        """(B,) Q-values."""
        return self.head(torch.cat([self.encoder(maps, goals, velocity), action], dim=1)).squeeze(1)
