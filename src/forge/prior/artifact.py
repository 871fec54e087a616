"""The skill-prior artifact: φ, π0, ψ, μ, Σ, the buffer, the config and a manifest, in one directory.

Layout::

    networks.safetensors   phi.*, actor.*, sf.* weights plus phi_mean, cov, cov_pinv
    config.json            the fully resolved PriorConfig
    manifest.json          embodiment, observation layout, dims, action scaling, training summary
    buffer/                the EpisodeBuffer (.npy per array)

Nothing is pickled; ``manifest.json`` is written last, so a directory that has it is complete.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch

from forge.errors import ForgeError
from forge.io import atomic_write_json, load_tensors, read_json, save_tensors
from forge.prior.buffer import EpisodeBuffer
from forge.prior.config import PriorConfig
from forge.prior.networks import Actor, FeatureNet, SuccessorFeatures

MANIFEST = "manifest.json"
NETWORKS = "networks.safetensors"
CONFIG = "config.json"
BUFFER_DIR = "buffer"
FORMAT = 1


def manifest_env_steps(manifest: Mapping[str, Any]) -> int:
    """Env steps a prior cost in all (exploration plus expert episodes and any bootstrap run), from its
    manifest; manifests written before that count existed give their exploration steps."""
    return int(manifest.get("pretraining_env_steps", manifest.get("env_steps", 0)))


class PriorNotFoundError(ForgeError):
    """A path that should hold a skill prior does not."""


@dataclass
class SkillPrior:
    """A pretrained prior for one embodiment; one prior serves every task of that embodiment.

    Networks take raw observations (the observation normaliser is inside them) and work in unit
    action space [-1, 1]; :meth:`act` maps to the env's action box with ``manifest["action_centre"]``
    and ``manifest["action_half_range"]`` (identity for cheetah and adroit, ×0.4 for the humanoid).
    """

    phi: FeatureNet
    actor: Actor
    sf: SuccessorFeatures
    phi_mean: torch.Tensor
    cov: torch.Tensor
    cov_pinv: torch.Tensor
    buffer: EpisodeBuffer
    config: PriorConfig
    manifest: dict[str, Any] = field(default_factory=dict)

    @property
    def feature_dim(self) -> int:
        return int(self.phi_mean.shape[0])

    @property
    def device(self) -> torch.device:
        return self.phi_mean.device

    def to(self, device: str | torch.device) -> "SkillPrior":
        """This prior with its networks and statistics on ``device`` (the buffer stays in host memory);
        ``self`` when it is already there. Fine-tuning on a GPU needs φ where the batches are."""
        device = torch.device(device)
        if self.device == device or (device.type == "cuda" and device.index is None and self.device.type == "cuda"):
            return self
        return dataclasses.replace(
            self,
            phi=copy.deepcopy(self.phi).to(device),
            actor=copy.deepcopy(self.actor).to(device),
            sf=copy.deepcopy(self.sf).to(device),
            phi_mean=self.phi_mean.to(device),
            cov=self.cov.to(device),
            cov_pinv=self.cov_pinv.to(device),
        )

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        """Centred features φ̃(s) = φ(s) - μ, without gradient (rows of Φ in skill inference)."""
        with torch.no_grad():
            return self.phi(obs) - self.phi_mean

    def features_of(self, observations: np.ndarray | torch.Tensor, chunk: int = 16384) -> torch.Tensor:
        """φ̃ of any number of raw observations (array or tensor), computed in chunks to bound memory."""
        obs = torch.as_tensor(np.array(observations, dtype=np.float32, copy=True)) if isinstance(observations, np.ndarray) else observations
        obs = obs.to(self.device, torch.float32)
        return torch.cat([self.features(obs[i : i + chunk]) for i in range(0, obs.shape[0], chunk)])

    def action_scale(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.actor.act_dim
        c = np.asarray(self.manifest.get("action_centre", [0.0] * d), np.float32)
        h = np.asarray(self.manifest.get("action_half_range", [1.0] * d), np.float32)
        return c, h

    def act(self, obs: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Deterministic env-space action(s) of π0 for observation(s) ``obs`` and skill(s) ``z``."""
        o = torch.as_tensor(np.asarray(obs, np.float32), device=self.device)
        zz = torch.as_tensor(np.asarray(z, np.float32), device=self.device)
        single = o.dim() == 1
        if single:
            o = o.unsqueeze(0)
        if zz.dim() == 1:
            zz = zz.unsqueeze(0).expand(o.shape[0], -1)
        with torch.no_grad():
            unit = self.actor(o, zz).cpu().numpy()
        c, h = self.action_scale()
        a = c + h * unit
        return a[0] if single else a

    def tensors(self) -> dict[str, torch.Tensor]:
        out: dict[str, torch.Tensor] = {}
        for prefix, module in (("phi", self.phi), ("actor", self.actor), ("sf", self.sf)):
            out.update({f"{prefix}.{k}": v for k, v in module.state_dict().items()})
        out.update(phi_mean=self.phi_mean, cov=self.cov, cov_pinv=self.cov_pinv)
        return out

    def save(self, directory: str | Path, save_buffer: bool = True) -> Path:
        """Write the artifact (buffer first, manifest last; every file atomically)."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        if save_buffer:
            self.buffer.save(directory / BUFFER_DIR)
        save_tensors(directory / NETWORKS, self.tensors())
        atomic_write_json(directory / CONFIG, self.config.to_dict())
        manifest = dict(self.manifest)
        manifest.update(
            format=FORMAT,
            obs_dim=self.phi.obs_dim,
            act_dim=self.actor.act_dim,
            feature_dim=self.feature_dim,
            phi_hidden=self.phi.hidden,
            phi_input_columns=self.phi.columns,
            actor_hidden=self.actor.hidden,
            sf_hidden=self.sf.hidden,
            n_critics=self.sf.n_critics,
            buffer=BUFFER_DIR,
            buffer_stats=self.buffer.stats(),
        )
        atomic_write_json(directory / MANIFEST, manifest)
        self.manifest = manifest
        return directory

    @classmethod
    def load(cls, directory: str | Path, device: str = "cpu", mmap: bool = True) -> "SkillPrior":
        directory = Path(directory)
        if not (directory / MANIFEST).is_file():
            raise PriorNotFoundError(
                f"{directory} holds no skill prior (no {MANIFEST}); create one with `forge pretrain --embodiment E --out {directory}`"
            )
        m = read_json(directory / MANIFEST)
        if m.get("format") != FORMAT:
            raise ForgeError(f"prior {directory} has format {m.get('format')}, this FORGE reads format {FORMAT}; re-run forge pretrain")
        config = PriorConfig.from_dict(read_json(directory / CONFIG))
        t = load_tensors(directory / NETWORKS, device)
        phi = FeatureNet(m["obs_dim"], m["feature_dim"], m["phi_hidden"], columns=m.get("phi_input_columns")).to(device)
        actor = Actor(m["obs_dim"], m["act_dim"], m["feature_dim"], m["actor_hidden"]).to(device)
        sf = SuccessorFeatures(m["obs_dim"], m["act_dim"], m["feature_dim"], m["sf_hidden"], m["n_critics"]).to(device)
        for prefix, module in (("phi", phi), ("actor", actor), ("sf", sf)):
            module.load_state_dict({k[len(prefix) + 1 :]: v for k, v in t.items() if k.startswith(prefix + ".")})
            module.eval()
        buffer = EpisodeBuffer.load(directory / m.get("buffer", BUFFER_DIR), mmap=mmap)
        return cls(phi, actor, sf, t["phi_mean"], t["cov"], t["cov_pinv"], buffer, config, m)


def open_prior(directory: str | Path, embodiment: str | None = None, device: str = "cpu") -> SkillPrior:
    """:meth:`SkillPrior.load`, with every way a prior directory can be unusable as one sentence that
    names it: no prior there, a damaged manifest, networks or buffer, or (with ``embodiment``) a prior
    of another body than the task's. What a run checks before any candidate trains."""
    directory = Path(directory)
    try:
        prior = SkillPrior.load(directory, device)
    except PriorNotFoundError:
        raise
    except ForgeError as exc:  # it names the damaged file
        raise ForgeError(f"{exc}, or make the prior {directory} again with forge pretrain") from None
    except Exception as exc:  # noqa: BLE001 - safetensors, torch and numpy each fail in their own way
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise ForgeError(
            f"the prior {directory} is damaged ({type(exc).__name__}{': ' + detail if detail else ''}); "
            "make it again with forge pretrain, or pass another --prior") from None
    have = prior.manifest.get("embodiment")
    if embodiment is not None and have != embodiment:
        raise ForgeError(f"the prior {directory} is of the {have!r} body, and this task needs a {embodiment!r} prior; "
                         f"pass one made with forge pretrain --embodiment {embodiment}")
    return prior
