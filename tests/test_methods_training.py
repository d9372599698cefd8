"""The shared training loop: falling loss, determinism, exact resume, safe checkpoints, DDP."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest
import torch

from equigrasp.errors import InvalidInputError
from equigrasp.methods.training import TrainConfig, fit, load_best, load_checkpoint, read_best, read_log


class Toy(torch.nn.Module):
    """y = w x + b with noise drawn from the batch's generator (as the real models do)."""

    def __init__(self):
        super().__init__()
        self.linear = torch.nn.Linear(3, 1)

    def loss(self, batch):
        noise = 0.01 * torch.randn(batch["x"].shape[0], 1, generator=batch["generator"])
        error = self.linear(batch["x"]) - batch["y"] + noise
        loss = (error**2).mean()
        return loss, {"loss/mse": float(loss.detach())}


def toy_data(n=64):
    g = torch.Generator().manual_seed(0)
    x = torch.randn(n, 3, generator=g)
    y = x @ torch.tensor([[1.0], [-2.0], [0.5]]) + 0.3
    return [{"x": x[i], "y": y[i]} for i in range(n)]


def collate(items):
    return {k: torch.stack([it[k] for it in items]) for k in items[0]}


def trained(out, steps, **kwargs):
    torch.manual_seed(123)  # the toy's initial weights only; fit itself draws from its own generators
    model = Toy()
    config = TrainConfig(steps=steps, batch_size=8, lr=0.05, log_every=1, checkpoint_every=5, **kwargs)
    fit(model, toy_data(), config, out, collate_fn=collate, log=None)
    return model


def test_loss_falls_and_is_logged(tmp_path):
    trained(tmp_path, 60)
    log = read_log(tmp_path / "log.csv")
    losses = [v for _, v in log["loss"]]
    assert len(losses) == 60 and sum(losses[-5:]) < 0.1 * sum(losses[:5])
    assert {"loss/mse", "lr", "seconds_per_step"} <= set(log)


def test_same_seed_same_weights_other_seed_other_weights(tmp_path):
    a, b = trained(tmp_path / "a", 12), trained(tmp_path / "b", 12)
    c = trained(tmp_path / "c", 12, seed=1)
    torch.testing.assert_close(a.state_dict(), b.state_dict(), rtol=0, atol=0)
    assert not torch.equal(a.linear.weight, c.linear.weight)


def test_a_resumed_run_ends_where_the_uninterrupted_run_ends(tmp_path):
    whole = trained(tmp_path / "whole", 20)
    trained(tmp_path / "split", 10)  # "killed" after its step-10 checkpoint
    resumed = trained(tmp_path / "split", 20)
    torch.testing.assert_close(resumed.state_dict(), whole.state_dict(), rtol=0, atol=0)
    steps = [s for s, _ in read_log(tmp_path / "split" / "log.csv")["loss"]]
    assert steps == list(range(1, 21))  # no step logged twice
    assert json.loads((tmp_path / "split" / "checkpoints" / "latest.json").read_text())["step"] == 20
    assert len(list((tmp_path / "split" / "checkpoints").glob("step-*"))) == 1


def test_rows_logged_after_the_last_checkpoint_are_dropped_on_resume(tmp_path):
    trained(tmp_path, 7)  # checkpoint at 5, final at 7
    (tmp_path / "checkpoints" / "latest.json").write_text(json.dumps({"step": 5, "folder": "step-00000007"}))
    trained(tmp_path, 9)
    steps = [s for s, _ in read_log(tmp_path / "log.csv")["loss"]]
    assert steps == list(range(1, 10))


def test_a_resumed_or_restarted_run_removes_what_killed_writes_left(tmp_path):
    """Issue 23: a run killed while writing latest.json left ``.latest.json.*.tmp`` for good."""
    import tempfile

    trained(tmp_path, 5)
    step = tmp_path / "checkpoints" / "step-00000005"
    folders = (tmp_path / "checkpoints", step, tmp_path, tmp_path / "best")
    kept = {p: p.read_bytes() for p in (*step.iterdir(), tmp_path / "checkpoints" / "latest.json")}
    (tmp_path / "notes.tmp").write_text("not a temporary of ours")
    for folder, name in zip(folders, ("latest.json", "model.safetensors", "log.csv", "model.safetensors")):
        folder.mkdir(exist_ok=True)
        os.close(tempfile.mkstemp(dir=folder, prefix=f".{name}.", suffix=".tmp")[0])  # as atomic_path names them
    assert all(list(f.glob(".*.tmp")) for f in folders)
    trained(tmp_path, 5)  # finished: it resumes at its end, writes nothing, and cleans up
    assert not any(list(f.glob(".*.tmp")) for f in folders)
    assert {p: p.read_bytes() for p in kept} == kept and (tmp_path / "notes.tmp").is_file()


def test_bad_checkpoint_and_bad_config_are_clear_errors(tmp_path):
    trained(tmp_path, 5)
    (tmp_path / "checkpoints" / "step-00000005" / "model.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(InvalidInputError, match="cannot resume"):
        load_checkpoint(tmp_path, Toy())
    for bad in ({"steps": 0}, {"lr": -1.0}, {"grad_clip_value": 0.0}, {"lr_gamma": 2.0}):
        with pytest.raises(InvalidInputError):
            TrainConfig(**bad)
    with pytest.raises(InvalidInputError, match="fewer than one batch"):
        fit(Toy(), toy_data(4), TrainConfig(batch_size=8), tmp_path / "x", collate_fn=collate, log=None)


def selected(out, steps):
    """A run validated on a target that the training data moves away from after a few steps:
    the best weights are those of an early checkpoint, not the last."""
    torch.manual_seed(123)
    model = Toy()
    x = torch.randn(16, 3, generator=torch.Generator().manual_seed(5))
    target = model.linear(x).detach() + 0.05  # near the initial weights: training moves away from it

    def validate():
        return {"mse": float(((model.linear(x) - target) ** 2).mean().detach()), "calls": 1.0}

    config = TrainConfig(steps=steps, batch_size=8, lr=0.05, log_every=1, checkpoint_every=2)
    fit(model, toy_data(), config, out, collate_fn=collate, log=None, validate=validate, select="mse")
    return model, validate


def test_validation_keeps_the_best_checkpoint_and_a_resumed_run_keeps_the_same(tmp_path):
    model, validate = selected(tmp_path / "whole", 12)
    log = read_log(tmp_path / "whole" / "log.csv")
    assert [s for s, _ in log["val/mse"]] == [2, 4, 6, 8, 10, 12]
    values = dict(log["val/mse"])
    best = read_best(tmp_path / "whole")
    assert best["name"] == "mse" and best["step"] == min(values, key=values.get) and best["step"] < 12
    last = validate()["mse"]
    assert load_best(tmp_path / "whole", model) == best
    assert validate()["mse"] == pytest.approx(best["value"], rel=1e-5) and best["value"] < last
    selected(tmp_path / "split", 6)
    resumed, _ = selected(tmp_path / "split", 12)
    assert read_best(tmp_path / "split") == best
    load_best(tmp_path / "split", resumed)
    torch.testing.assert_close(resumed.state_dict(), model.state_dict(), rtol=0, atol=0)
    assert load_best(tmp_path / "nothing", Toy()) is None
    with pytest.raises(InvalidInputError, match="select needs"):
        fit(Toy(), toy_data(), TrainConfig(steps=1, batch_size=8), tmp_path / "y", collate_fn=collate, log=None,
            select="mse")
    with pytest.raises(InvalidInputError, match="not among the validation terms"):
        fit(Toy(), toy_data(), TrainConfig(steps=1, batch_size=8), tmp_path / "z", collate_fn=collate, log=None,
            validate=lambda: {"a": 1.0}, select="mse")


def test_lr_schedule_steps_down_to_its_floor():
    config = TrainConfig(lr=1e-3, lr_gamma=0.5, lr_step=10, min_lr=1e-4)
    assert [config.lr_at(s) for s in (0, 9, 10, 25, 1000)] == [1e-3, 1e-3, 5e-4, 2.5e-4, 1e-4]


def test_two_process_ddp_run_keeps_the_ranks_identical(tmp_path):
    script = tmp_path / "ddp.py"
    script.write_text(textwrap.dedent(f"""
        import sys, torch
        sys.path.insert(0, {os.path.dirname(__file__)!r})
        from test_methods_training import Toy, toy_data, collate
        from equigrasp.methods.training import TrainConfig, fit
        torch.manual_seed(123)
        model = Toy()
        fit(model, toy_data(), TrainConfig(steps=6, batch_size=4, lr=0.05, log_every=1, checkpoint_every=3),
            {str(tmp_path / "run")!r}, collate_fn=collate, log=None)
        rank = torch.distributed.get_rank()
        torch.save({{k: v for k, v in model.state_dict().items()}}, {str(tmp_path)!r} + f"/rank{{rank}}.pt")
    """))
    env = dict(os.environ, OMP_NUM_THREADS="1")
    run = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port",
                          "29517", str(script)], capture_output=True, text=True, timeout=240, env=env)
    assert run.returncode == 0, run.stderr[-3000:]
    # our own test files, written just above: safe to load with weights_only
    a = torch.load(tmp_path / "rank0.pt", weights_only=True)
    b = torch.load(tmp_path / "rank1.pt", weights_only=True)
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    steps = [s for s, _ in read_log(tmp_path / "run" / "log.csv")["loss"]]
    assert steps == list(range(1, 7))  # rank 0 alone logs


def test_resuming_with_other_settings_is_refused(tmp_path):
    trained(tmp_path, 5)
    with pytest.raises(InvalidInputError, match="seed"):
        trained(tmp_path, 10, seed=3)
    trained(tmp_path, 10)  # more steps: fine
