"""Pretraining stopped part-way (Ctrl-C, SIGTERM, a crash after a periodic checkpoint), in exploration
or in training, continues bit for bit: the buffer and the prior written after a resume equal those of
an uninterrupted pretraining."""

from __future__ import annotations

import io
import json
import logging
import os
import signal
import sys

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from forge.cli import build_app
from forge.errors import ForgeError, Interrupted
from forge.prior import PriorConfig, PriorTrainer, pretrain
from forge.prior.pretrain import EXPLORE_DIR, EXPLORE_PARTIAL, METRICS_FILE, RUN_FILE, TRAIN_CHECKPOINT
from forge.prior.exploration import EXPLORE_STATE, _Exploration, explore
from forge.stopping import Terminated, stop_on_sigterm
from helpers import TINY_PRIOR as TINY



def tiny_config(**kw) -> PriorConfig:
    return PriorConfig.from_preset("cpu", **{**TINY, **kw})


@pytest.fixture(scope="module")
def buffer():
    buf, _ = explore("cheetah", tiny_config(), progress=False, device="cpu")
    return buf


def trainer(buffer, **kw) -> PriorTrainer:
    return PriorTrainer(buffer, tiny_config(**kw), np.zeros(6, np.float32), np.ones(6, np.float32), "cpu")


def tensors(t: PriorTrainer) -> dict[str, torch.Tensor]:
    out = {f"hilp.{k}": v for k, v in t.hilp.state_dict().items()}
    out.update({f"agent.{k}": v for k, v in t.agent.state_dict().items()})
    out.update(cov=t.cov, cov_pinv=t.cov_pinv)
    return out


@pytest.fixture
def signals_restored():
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for s, handler in saved.items():
        signal.signal(s, handler)
    from forge import stopping

    stopping._received.clear()


def signal_at_step(monkeypatch, step: int, signum: int = signal.SIGINT) -> None:
    """The signal arrives in the middle of gradient step ``step`` (between its φ and ψ updates)."""
    real_update = PriorTrainer.step

    def step_with_signal(self):
        if self.steps + 1 == step:
            os.kill(os.getpid(), signum)
        return real_update(self)

    monkeypatch.setattr(PriorTrainer, "step", step_with_signal)


def test_a_trainer_restored_from_its_checkpoint_continues_bit_for_bit(buffer, monkeypatch, signals_restored):
    straight = trainer(buffer)
    straight.train(120, progress=False)

    stopped, saved = trainer(buffer), []

    def checkpoint() -> None:
        blob = io.BytesIO()
        torch.save(stopped.state_dict(), blob)
        saved.append((stopped.steps, blob.getvalue()))

    signal_at_step(monkeypatch, 70)
    with pytest.raises(KeyboardInterrupt):
        stopped.train(120, progress=False, checkpoint=checkpoint, checkpoint_every=50)
    monkeypatch.undo()
    assert [s for s, _ in saved] == [50, 70]  # the periodic one, then the stop's, after step 70 completed

    for steps_at, blob in saved:  # from the stop, and from the periodic save (what a SIGKILL leaves)
        resumed = trainer(buffer)
        resumed.load_state_dict(torch.load(io.BytesIO(blob), weights_only=True))
        assert resumed.steps == steps_at
        summary = resumed.train(120, progress=False)
        assert summary["grad_steps"] == 120
        want, got = tensors(straight), tensors(resumed)
        assert want.keys() == got.keys()
        for k in want:
            assert torch.equal(want[k], got[k]), k


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The prior of one uninterrupted pretraining, which every resumed one must equal."""
    out = tmp_path_factory.mktemp("straight")
    pretrain("cheetah", tiny_config(), out, progress=False)
    return out


def test_pretrain_stopped_by_sigterm_resumes_to_the_uninterrupted_prior(reference, tmp_path, monkeypatch,
                                                                      signals_restored, caplog):
    cfg = tiny_config()
    out = tmp_path / "stopped"
    stop_on_sigterm()
    signal_at_step(monkeypatch, 80, signal.SIGTERM)
    with pytest.raises(Interrupted, match="stopped by SIGTERM at gradient step 80 of 120") as caught:
        pretrain("cheetah", cfg, out, progress=False, checkpoint_every=0)
    assert "run the same forge pretrain command" in str(caught.value)
    assert not isinstance(caught.value, Terminated)
    assert (out / TRAIN_CHECKPOINT).is_file() and not (out / "manifest.json").exists()
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL  # a second SIGTERM would have killed
    monkeypatch.undo()

    def no_explore(*a, **k):
        raise AssertionError("exploration ran again")

    monkeypatch.setattr(sys.modules["forge.prior.pretrain"], "explore", no_explore)
    record = json.loads((out / RUN_FILE).read_text())  # as if an older FORGE had begun it
    (out / RUN_FILE).write_text(json.dumps(dict(record, software=dict(record["software"], forge="0.0.1"))))
    with caplog.at_level(logging.WARNING, logger="forge.prior.pretrain"):
        prior = pretrain("cheetah", cfg, out, progress=False)
    assert f"begun under other software (forge: 0.0.1 -> {record['software']['forge']})" in caplog.text
    assert prior.manifest["software"] == record["software"]  # the software that finished it
    assert prior.manifest["earlier_software"] == [dict(record["software"], forge="0.0.1")]  # and what began it
    assert json.loads((out / RUN_FILE).read_text())["earlier_software"] == prior.manifest["earlier_software"]
    assert (out / "networks.safetensors").read_bytes() == (reference / "networks.safetensors").read_bytes()
    assert not (out / TRAIN_CHECKPOINT).exists()  # gone once the prior is written
    assert prior.manifest["training"]["train"]["grad_steps"] == 120
    steps = lambda d: [line.split(",")[0] for line in (d / METRICS_FILE).read_text().splitlines()]  # noqa: E731
    assert steps(out) == steps(reference)  # the rows logged before the stop are kept


def test_a_checkpoint_from_other_settings_is_refused_and_a_longer_training_continues(tmp_path, monkeypatch,
                                                                                      signals_restored):
    out = tmp_path / "p"
    signal_at_step(monkeypatch, 40)
    with pytest.raises(Interrupted, match="stopped by Ctrl-C at gradient step 40 of 120"):
        pretrain("cheetah", tiny_config(), out, progress=False)
    monkeypatch.undo()
    with pytest.raises(ForgeError, match=r"other settings \(lr\)"):
        pretrain("cheetah", tiny_config(lr=1e-3), out, progress=False)
    with pytest.raises(ForgeError, match="past --train-steps"):
        pretrain("cheetah", tiny_config(train_steps=30), out, progress=False)
    prior = pretrain("cheetah", tiny_config(train_steps=150), out, progress=False)
    assert prior.manifest["training"]["train"]["grad_steps"] == 150


def test_a_damaged_checkpoint_is_named_with_the_way_out(tmp_path, monkeypatch, signals_restored):
    out = tmp_path / "p"
    signal_at_step(monkeypatch, 10)
    with pytest.raises(Interrupted):
        pretrain("cheetah", tiny_config(), out, progress=False)
    monkeypatch.undo()
    (out / TRAIN_CHECKPOINT).write_bytes(b"not a checkpoint")
    with pytest.raises(ForgeError, match=f"cannot read the training checkpoint {out / TRAIN_CHECKPOINT}.*delete it"):
        pretrain("cheetah", tiny_config(), out, progress=False)
    with pytest.raises(ForgeError, match="checkpoint_every must be >= 0"):
        pretrain("cheetah", tiny_config(), out, progress=False, checkpoint_every=-1)


def test_forge_pretrain_ctrl_c_exits_130_and_names_the_way_on(tmp_path, monkeypatch, signals_restored):
    out = tmp_path / "p"
    args = ["pretrain", "--embodiment", "cheetah", "--out", str(out), "--quiet", "--checkpoint-every", "0",
            *[a for k, v in TINY.items() for a in ("--set", f"{k}={v}")]]
    signal_at_step(monkeypatch, 60)
    res = CliRunner().invoke(build_app(), args)
    assert res.exit_code == 130, res.output
    assert "stopped by Ctrl-C at gradient step 60 of 120" in " ".join(res.output.split())
    monkeypatch.undo()
    res = CliRunner().invoke(build_app(), args)
    assert res.exit_code == 0, res.output
    assert not (out / TRAIN_CHECKPOINT).exists() and (out / "manifest.json").is_file()


# ---------------------------------------------------------------- exploration


def during_episode(monkeypatch, episode: int, action) -> None:
    """``action()`` happens as episode ``episode`` (0-based) starts: a signal, noted until it ends, or a crash."""
    real_episode = _Exploration._episode

    def episode_with(self, env, bar):
        if self.episode == episode:
            action()
        return real_episode(self, env, bar)

    monkeypatch.setattr(_Exploration, "_episode", episode_with)


def same_buffers(a, b) -> None:
    assert len(a) == len(b) and a.num_episodes == b.num_episodes
    for name in ("observations", "actions", "next_observations", "terminated", "truncated"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    for k in a.fields:
        assert np.array_equal(a.fields[k], b.fields[k], equal_nan=True), k


def test_exploration_stopped_after_an_episode_continues_to_the_same_buffer(buffer, tmp_path, monkeypatch,
                                                                           signals_restored):
    directory = tmp_path / "partial"
    during_episode(monkeypatch, 4, lambda: os.kill(os.getpid(), signal.SIGINT))  # the agent acts from step 300 on
    with pytest.raises(KeyboardInterrupt):
        explore("cheetah", tiny_config(), progress=False, device="cpu", checkpoint_dir=directory)
    monkeypatch.undo()
    assert (directory / EXPLORE_STATE).is_file() and sorted(p.name for p in directory.glob("chunk-*")) == ["chunk-00000"]
    resumed, summary = explore("cheetah", tiny_config(), progress=False, device="cpu", checkpoint_dir=directory)
    same_buffers(resumed, buffer)  # the module's buffer: one uninterrupted exploration
    assert summary["env_steps"] == 600 and summary["episodes"] == 6
    assert summary["agent_updates"] == buffer.meta["explore"]["agent_updates"]


def test_a_crash_loses_only_the_episodes_after_the_last_periodic_checkpoint(buffer, tmp_path, monkeypatch):
    directory = tmp_path / "partial"

    def crash():
        raise RuntimeError("the machine went away")

    during_episode(monkeypatch, 5, crash)
    with pytest.raises(RuntimeError):
        explore("cheetah", tiny_config(), progress=False, device="cpu", checkpoint_dir=directory, checkpoint_every=250)
    monkeypatch.undo()
    saved = torch.load(directory / EXPLORE_STATE, weights_only=True)
    assert (saved["step"], saved["chunks"]) == (500, 2)  # saved at the episode ends past 250 and 500
    resumed, _ = explore("cheetah", tiny_config(), progress=False, device="cpu", checkpoint_dir=directory)
    same_buffers(resumed, buffer)
    with pytest.raises(ForgeError, match=r"other settings \(explore.noise_std\)"):
        explore("cheetah", tiny_config(**{"explore.noise_std": 0.3}), progress=False, device="cpu", checkpoint_dir=directory)
    (directory / "chunk-00001" / "unit_actions.npy").write_bytes(b"damaged")
    with pytest.raises(ForgeError, match="cannot read the exploration checkpoint.*delete the directory"):
        explore("cheetah", tiny_config(), progress=False, device="cpu", checkpoint_dir=directory)


def test_pretrain_stopped_in_exploration_resumes_to_the_uninterrupted_prior(reference, tmp_path, monkeypatch,
                                                                           signals_restored):
    cfg = tiny_config()
    out = tmp_path / "stopped"
    stop_on_sigterm()
    during_episode(monkeypatch, 3, lambda: os.kill(os.getpid(), signal.SIGTERM))
    with pytest.raises(Interrupted, match="stopped by SIGTERM during exploration") as caught:
        pretrain("cheetah", cfg, out, progress=False)
    assert "run the same forge pretrain command to continue" in str(caught.value)
    assert (out / EXPLORE_DIR / EXPLORE_PARTIAL / EXPLORE_STATE).is_file()
    monkeypatch.undo()
    pretrain("cheetah", cfg, out, progress=False)
    assert (out / "networks.safetensors").read_bytes() == (reference / "networks.safetensors").read_bytes()
    assert not (out / EXPLORE_DIR / EXPLORE_PARTIAL).exists()  # gone once explore/ is complete
