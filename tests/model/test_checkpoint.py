"""Checkpoint folders: safetensors + JSON, round trips, refusal of foreign or broken folders."""

from __future__ import annotations

import json
from dataclasses import dataclass

import pytest
import torch
from safetensors.torch import load_file

from pgr2m.errors import InputError
from pgr2m.files import sha256_file
from pgr2m.model.checkpoint import (
    load_checkpoint,
    load_optimizer_state,
    model_from_checkpoint,
    model_hash,
    save_checkpoint,
    weights_to_be_loaded,
)
from pgr2m.model.config_json import config_from_dict, config_to_dict

_KAIMING, _NORMAL = torch.nn.init.kaiming_uniform_, torch.nn.init.normal_


@dataclass(frozen=True)
class _Cfg:
    width: int = 8
    dilations: tuple[int, ...] = (9, 3, 1)
    lr: float = 1e-4
    name: str = "tiny"


class _Net(torch.nn.Module):
    def __init__(self, cfg: _Cfg):
        super().__init__()
        self.a = torch.nn.Linear(4, cfg.width)
        self.b = torch.nn.Linear(cfg.width, 4)
        self.tied = self.a.weight  # an alias: stored once per name
        self.register_buffer("initted", torch.tensor(True))

    def forward(self, x):
        return self.b(torch.relu(self.a(x)))


def _trained(steps: int = 3):
    torch.manual_seed(0)
    net = _Net(_Cfg())
    opt = torch.optim.AdamW(net.parameters(), lr=1e-2, betas=(0.9, 0.99))
    x = torch.randn(16, 4)
    for _ in range(steps):
        opt.zero_grad()
        net(x).pow(2).mean().backward()
        opt.step()
    return net, opt, x


def test_round_trip_restores_outputs_and_config(tmp_path):
    net, opt, x = _trained()
    save_checkpoint(tmp_path / "ck", net, _Cfg(), "toy", extra={"step": 3, "metrics": {"loss": 0.5}})
    ck = load_checkpoint(tmp_path / "ck", kind="toy")
    assert ck.kind == "toy" and ck.extra == {"step": 3, "metrics": {"loss": 0.5}}
    cfg = config_from_dict(_Cfg, ck.config)
    assert cfg == _Cfg() and isinstance(cfg.dilations, tuple)
    fresh = _Net(cfg)
    fresh.load_state_dict(ck.state_dict)
    assert torch.equal(fresh(x), net(x))
    assert bool(ck.state_dict["initted"])


def test_files_are_safetensors_and_json_no_pickle(tmp_path):
    net, opt, _ = _trained()
    folder = save_checkpoint(tmp_path / "ck", net, _Cfg(), "toy", optimizer=opt)
    names = sorted(p.name for p in folder.iterdir())
    assert names == ["config.json", "model.safetensors", "optimizer.json", "optimizer.safetensors"]
    doc = json.loads((folder / "config.json").read_text())
    assert doc["kind"] == "toy" and doc["version"] == 1 and doc["config"]["dilations"] == [9, 3, 1]
    assert doc["model_sha256"] == sha256_file(folder / "model.safetensors") == model_hash(folder)
    # an independent reader sees the same weights
    raw = load_file(str(folder / "model.safetensors"))
    assert torch.equal(raw["a.weight"], net.a.weight.detach())
    assert torch.equal(raw["tied"], net.a.weight.detach())


def test_same_model_same_bytes(tmp_path):
    net, opt, _ = _trained()
    save_checkpoint(tmp_path / "one", net, _Cfg(), "toy", optimizer=opt, extra={"s": 1})
    save_checkpoint(tmp_path / "two", net, _Cfg(), "toy", optimizer=opt, extra={"s": 1})
    for name in ("model.safetensors", "config.json", "optimizer.safetensors", "optimizer.json"):
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes(), name


def test_optimizer_resume_continues_identically(tmp_path):
    net, opt, x = _trained(steps=3)
    save_checkpoint(tmp_path / "ck", net, _Cfg(), "toy", optimizer=opt)
    net2 = _Net(_Cfg())
    net2.load_state_dict(load_checkpoint(tmp_path / "ck").state_dict)
    opt2 = torch.optim.AdamW(net2.parameters(), lr=5.0)  # wrong lr: must be restored from the file
    assert load_optimizer_state(tmp_path / "ck", opt2)
    assert opt2.param_groups[0]["lr"] == 1e-2 and opt2.param_groups[0]["betas"] == (0.9, 0.99)
    for n, o in ((net, opt), (net2, opt2)):
        o.zero_grad()
        n(x).pow(2).mean().backward()
        o.step()
    for p, q in zip(net.parameters(), net2.parameters(), strict=True):
        assert torch.equal(p, q)


def test_no_optimizer_files_means_false(tmp_path):
    net, opt, _ = _trained()
    save_checkpoint(tmp_path / "ck", net, _Cfg(), "toy")
    assert not load_checkpoint(tmp_path / "ck").has_optimizer
    assert load_optimizer_state(tmp_path / "ck", opt) is False


def test_loose_tensors_round_trip(tmp_path):
    net, _, _ = _trained()
    rng = torch.get_rng_state()
    save_checkpoint(tmp_path / "ck", net, _Cfg(), "toy", tensors={"rng.torch": rng})
    assert torch.equal(load_checkpoint(tmp_path / "ck").tensors["rng.torch"], rng)


def test_wrong_kind_and_broken_folders_are_refused(tmp_path):
    net, _, _ = _trained()
    save_checkpoint(tmp_path / "ck", net, _Cfg(), "toy")
    with pytest.raises(InputError, match="expected a 'tokenizer'"):
        load_checkpoint(tmp_path / "ck", kind="tokenizer")
    with pytest.raises(InputError, match="not found"):
        load_checkpoint(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="config.json"):
        load_checkpoint(tmp_path / "empty")
    # weights replaced after the config was written: the hash no longer matches
    other = _Net(_Cfg())
    save_checkpoint(tmp_path / "other", other, _Cfg(), "toy")
    replacement = (tmp_path / "other" / "model.safetensors").read_bytes()
    (tmp_path / "ck" / "model.safetensors").write_bytes(replacement)
    with pytest.raises(InputError, match="hash"):
        load_checkpoint(tmp_path / "ck")


def test_config_from_dict_rejects_unknown_keys():
    d = config_to_dict(_Cfg())
    d["bogus"] = 1
    with pytest.raises(InputError, match="bogus"):
        config_from_dict(_Cfg, d)
    assert config_from_dict(_Cfg, d, strict=False) == _Cfg()
    assert config_from_dict(_Cfg, {"width": 3}) == _Cfg(width=3)  # missing keys keep defaults


def test_a_damaged_config_is_refused_before_the_model_is_built(tmp_path):
    """model_from_checkpoint loads the weights it saved; a config.json edited afterwards (a width of a million,
    a negative or a text width) is an InputError naming the folder and what does not fit, before any weight is loaded."""
    net, _, x = _trained()
    save_checkpoint(tmp_path / "ck", net, _Cfg(), "toy")
    back = model_from_checkpoint(load_checkpoint(tmp_path / "ck"), _Net, _Cfg)
    assert torch.equal(back(x), net(x))
    config = tmp_path / "ck" / "config.json"
    doc = json.loads(config.read_text())
    for width, said in ((10**6, r"4 of another shape \(a.bias \(8,\) where the config builds \(1000000,\)"),
                        (-1, "cannot build a _Net"), ("8", "_Cfg.width: '8' is not a whole number"),
                        (True, "_Cfg.width: True is not a whole number")):
        doc["config"]["width"] = width
        config.write_text(json.dumps(doc))
        with pytest.raises(InputError, match=said) as err:
            model_from_checkpoint(load_checkpoint(tmp_path / "ck"), _Net, _Cfg)
        assert str(tmp_path / "ck") in str(err.value)


def test_non_finite_or_integer_weights_are_refused(tmp_path):
    """One NaN in a weight made every generated motion the same meaningless one, exit 0 (an audit); integer
    weights were cast and loaded. Both are refused, naming the tensor."""
    net, _, _ = _trained()
    with torch.no_grad():
        net.b.bias[1] = float("nan")
    save_checkpoint(tmp_path / "nan", net, _Cfg(), "toy")
    with pytest.raises(InputError, match="NaN or infinite values in b.bias"):
        model_from_checkpoint(load_checkpoint(tmp_path / "nan"), _Net, _Cfg)
    ints = {k: (v.to(torch.int32) if k == "b.weight" else v) for k, v in _trained()[0].state_dict().items()}
    save_checkpoint(tmp_path / "int", ints, _Cfg(), "toy")
    with pytest.raises(InputError, match="holds b.weight as torch.int32, where the model's is torch.float32"):
        model_from_checkpoint(load_checkpoint(tmp_path / "int"), _Net, _Cfg)


def test_a_loaded_checkpoint_carries_the_digest_it_was_checked_against(tmp_path):
    net, _, _ = _trained()
    save_checkpoint(tmp_path / "ck", net, _Cfg(), "toy")
    assert load_checkpoint(tmp_path / "ck").sha256 == model_hash(tmp_path / "ck")
    assert load_checkpoint(tmp_path / "ck", verify=False).sha256 == ""     # not checked: not claimed


def test_modules_built_for_loading_draw_no_random_weights_and_load_the_same():
    torch.manual_seed(3)
    before = torch.get_rng_state()
    with weights_to_be_loaded():
        blank = _Net(_Cfg())
    assert torch.equal(torch.get_rng_state(), before)                     # nothing was drawn
    assert torch.nn.init.kaiming_uniform_ is _KAIMING                      # the initialisers are back
    net, _, x = _trained()
    blank.load_state_dict(net.state_dict())
    assert torch.equal(blank(x), net(x))
    ahead = torch.get_rng_state()
    _Net(_Cfg())                                                           # outside: initialised as usual
    assert not torch.equal(torch.get_rng_state(), ahead)


def test_the_initialisers_come_back_when_building_fails():
    with pytest.raises(ValueError, match="broken"), weights_to_be_loaded():
        torch.nn.Linear(2, 2)
        raise ValueError("broken")
    assert torch.nn.init.kaiming_uniform_ is _KAIMING and torch.nn.init.normal_ is _NORMAL
    w = torch.empty(64)
    torch.nn.init.normal_(w)
    assert w.std() > 0.5
