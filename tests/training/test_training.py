"""The generic training loop: schedule, logs, checkpoints, exact resume, seed determinism, refusals."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass

import pytest
import torch
from torch.utils.data import Dataset

from pgr2m.errors import InputError
from pgr2m.model.checkpoint import load_checkpoint
from pgr2m.training.loop import StepOutput, TrainConfig, learning_rate, train


@dataclass(frozen=True)
class _Cfg:
    width: int = 8


class _Net(torch.nn.Module):
    def __init__(self, cfg: _Cfg = _Cfg()):
        super().__init__()
        self.lin = torch.nn.Linear(3, cfg.width)
        self.out = torch.nn.Linear(cfg.width, 1)

    def forward(self, x):
        return self.out(torch.tanh(self.lin(x)))


class _Noisy(Dataset):
    """y = x·w + noise, the noise drawn from the global RNG in __getitem__ (like a random crop)."""

    def __len__(self):
        return 20

    def __getitem__(self, i):
        g = torch.Generator().manual_seed(i)
        x = torch.randn(3, generator=g)
        return x, (x.sum() + 0.1 * torch.randn(())).reshape(1)


def _step(model, batch, step):
    x, y = batch
    loss = torch.nn.functional.mse_loss(model(x), y)
    return StepOutput(loss, {"mse": loss.detach(), "dummy": float(step)})


def _val(model, step):
    g = torch.Generator().manual_seed(99)
    x = torch.randn(16, 3, generator=g)
    return {"val_mse": torch.nn.functional.mse_loss(model(x), x.sum(-1, keepdim=True))}


CFG = TrainConfig(steps=12, batch_size=4, lr=1e-2, warmup_steps=3, milestones=(8,), gamma=0.5, eval_every=4,
                  log_every=2, checkpoint_every=6, seed=5)


def _run(out, steps=12, resume=False, seed=5, plot=False):
    torch.manual_seed(0)
    cfg = TrainConfig(**{**CFG.__dict__, "steps": steps, "seed": seed})
    return train(model=_Net(), dataset=_Noisy(), step_fn=_step, config=cfg, out=out, kind="toy",
                 model_config=_Cfg(), validate=_val, select="val_mse", resume=resume, progress=False,
                 plot=plot, extra={"data": "noisy"})


def test_learning_rate_schedule():
    cfg = TrainConfig(lr=1.0, warmup_steps=3, milestones=(5, 7), gamma=0.1)
    got = [learning_rate(i, cfg) for i in range(9)]
    want = [1 / 4, 2 / 4, 3 / 4, 1, 1, 0.1, 0.1, 0.01, 0.01]
    assert got == pytest.approx(want)


def test_outputs_logs_and_checkpoints(tmp_path):
    res = _run(tmp_path / "run", plot=True)
    out = tmp_path / "run"
    assert res.step == 12 and "val_mse" in res.val_metrics and res.best is not None
    for name in ("train_log.csv", "val_log.csv", "log.jsonl", "curves.png"):
        assert (out / name).is_file(), name
    rows = list(csv.DictReader(open(out / "train_log.csv")))
    assert [int(r["step"]) for r in rows] == [2, 4, 6, 8, 10, 12]
    assert {"loss", "mse", "lr", "steps_per_s"} <= set(rows[0])
    val = list(csv.DictReader(open(out / "val_log.csv")))
    assert [int(r["step"]) for r in val] == [4, 8, 12]
    records = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert len(records) == 9 and {r["split"] for r in records} == {"train", "val"}
    assert (out / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    last = load_checkpoint(out / "last", kind="toy")
    assert last.extra["step"] == 12 and last.extra["data"] == "noisy" and last.has_optimizer
    assert last.extra["train_config"]["steps"] == 12
    best = load_checkpoint(out / "best", kind="toy")
    assert best.extra["best"] == pytest.approx(min(float(r["val_mse"]) for r in val), rel=1e-5)
    assert not best.has_optimizer


def test_resume_continues_exactly_like_an_uninterrupted_run(tmp_path):
    _run(tmp_path / "full", steps=12)
    _run(tmp_path / "part", steps=6)  # checkpoint_every=6: last at step 6
    _run(tmp_path / "part", steps=12, resume=True)
    a = load_checkpoint(tmp_path / "full" / "last").state_dict
    b = load_checkpoint(tmp_path / "part" / "last").state_dict
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    rows = list(csv.DictReader(open(tmp_path / "part" / "train_log.csv")))
    assert [int(r["step"]) for r in rows] == [2, 4, 6, 8, 10, 12]
    full_rows = list(csv.DictReader(open(tmp_path / "full" / "train_log.csv")))
    assert [r["loss"] for r in rows] == [r["loss"] for r in full_rows]


def test_same_seed_same_bytes_other_seed_differs(tmp_path):
    _run(tmp_path / "a", seed=1)
    _run(tmp_path / "b", seed=1)
    _run(tmp_path / "c", seed=2)
    blob = {n: (tmp_path / n / "last" / "model.safetensors").read_bytes() for n in "abc"}
    assert blob["a"] == blob["b"] and blob["a"] != blob["c"]


def test_refuses_to_overwrite_or_resume_nothing(tmp_path):
    _run(tmp_path / "run", steps=6)
    with pytest.raises(InputError, match="--resume"):
        _run(tmp_path / "run", steps=6)
    with pytest.raises(InputError, match="nothing to resume"):
        _run(tmp_path / "fresh", resume=True)


def test_too_small_dataset_is_a_clear_error(tmp_path):
    cfg = TrainConfig(**{**CFG.__dict__, "batch_size": 64})
    with pytest.raises(InputError, match="fewer than one batch"):
        train(model=_Net(), dataset=_Noisy(), step_fn=_step, config=cfg, out=tmp_path / "r", kind="toy",
              model_config=_Cfg(), progress=False)


@pytest.mark.slow
def test_torchrun_two_processes_on_cpu(tmp_path):
    """DDP under torchrun (gloo, 2 CPU processes): both ranks finish, rank 0 alone writes the run."""
    import subprocess
    import sys
    from pathlib import Path

    script = tmp_path / "ddp.py"
    script.write_text(
        "import sys, torch\n"
        f"sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
        "torch.set_num_threads(1)\n"
        "import test_training as t\n"
        "from pgr2m.training.loop import train, TrainConfig\n"
        "cfg = TrainConfig(**{**t.CFG.__dict__, 'steps': 6})\n"
        "r = train(model=t._Net(), dataset=t._Noisy(), step_fn=t._step, config=cfg, out=sys.argv[1], kind='toy',\n"
        "          model_config=t._Cfg(), validate=t._val, select='val_mse', progress=False, plot=False)\n"
        "import os, pathlib\n"
        "pathlib.Path(sys.argv[1] + '.rank' + os.environ['RANK']).write_text(f'done {r.step}')\n")
    torchrun = Path(sys.executable).with_name("torchrun")
    out = tmp_path / "run"
    proc = subprocess.run([str(torchrun), "--nproc_per_node", "2", str(script), str(out)], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    # each rank reports in its own file (the two ranks' stdout lines can interleave)
    assert [(tmp_path / f"run.rank{r}").read_text() for r in (0, 1)] == ["done 6", "done 6"]
    assert load_checkpoint(out / "last").extra["step"] == 6
