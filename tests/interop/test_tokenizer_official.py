"""The official-checkpoint key map, on state dicts built in the official layout (official code)."""

from __future__ import annotations

import argparse
import json

import pytest
import torch

from pgr2m.errors import InputError
from pgr2m.interop.loading import load_tokenizer
from pgr2m.interop.official_tokenizer import load_official_tokenizer, map_official_state_dict


def official_layout(width=16, feats=263, stages=6, k=8, depth=3, codes=392, seed=0) -> dict[str, torch.Tensor]:
    """Random tensors under the official names and shapes of official code (written from the list, not from
    our modules)."""
    g = torch.Generator().manual_seed(seed)
    sd: dict[str, torch.Tensor] = {}

    def conv(name, cout, cin, kernel):
        sd[f"{name}.weight"] = torch.randn(cout, cin, kernel, generator=g)
        sd[f"{name}.bias"] = torch.randn(cout, generator=g)

    conv("encoder.model.0", width, feats, 3)
    for i in (2, 3):
        conv(f"encoder.model.{i}.0", width, width, 4)
        for j in range(depth):
            conv(f"encoder.model.{i}.1.model.{j}.conv1", width, width, 3)
            conv(f"encoder.model.{i}.1.model.{j}.conv2", width, width, 1)
    conv("encoder.model.4", width, width, 3)
    conv("decoder.model.0", width, width, 3)
    for i in (2, 3):
        for j in range(depth):
            conv(f"decoder.model.{i}.0.model.{j}.conv1", width, width, 3)
            conv(f"decoder.model.{i}.0.model.{j}.conv2", width, width, 1)
        conv(f"decoder.model.{i}.2", width, width, 3)
    conv("decoder.model.4", width, width, 3)
    conv("decoder.model.6", feats, width, 3)
    sd["pc_encoder.codebook.weight"] = torch.randn(codes, width, generator=g)
    for s in range(stages):
        sd[f"rvq.layers.{s}.codebook"] = torch.randn(k, width, generator=g)
        for p in ("to_q", "to_k", "to_v"):
            sd[f"rvq.layers.{s}.attn.{p}.weight"] = torch.randn(width, width, generator=g)
            sd[f"rvq.layers.{s}.attn.{p}.bias"] = torch.randn(width, generator=g)
        for p in ("norm_q", "norm_k"):
            sd[f"rvq.layers.{s}.attn.{p}.weight"] = torch.randn(width, generator=g)
    return sd


def _bundle(tmp_path, sd, args=None):
    torch.save({"net": sd, "nb_iter": 300000}, tmp_path / "net_best_fid.pth")
    if args is not None:
        (tmp_path / "arguments.yaml").write_text(json.dumps(args))
    return tmp_path


def test_release_layout_has_121_tensors_and_maps_one_to_one():
    sd = official_layout()
    assert len(sd) == 121  # official code
    mapped = map_official_state_dict(sd)
    assert len(mapped) == 121 and len(set(mapped)) == 121


def test_loaded_weights_land_where_they_belong(tmp_path):
    sd = official_layout()
    args = {"code_dim": 16, "nb_code": 392, "down_t": 2, "depth": 3, "dilation_growth_rate": 3,
            "rvq_num_quantizers": 6, "rvq_nb_code": 8, "rvq_vq_loss_beta": 0.25, "params_soft_ent_loss": 0.01,
            "rvq_loss_weight": 0.02, "pdrop_res": 0.1, "rvq_residual_ratio": 1.0, "dataname": "t2m"}
    tok = load_tokenizer(_bundle(tmp_path, sd, args))
    c = tok.config
    assert (c.width, c.num_stages, c.codebook_size, c.depth, c.backend) == (16, 6, 8, 3, "pgr2m")
    assert not tok.training
    pairs = {
        "encoder.model.0.weight": tok.encoder.input.weight,
        "encoder.model.2.0.weight": tok.encoder.down[0].conv.weight,
        "encoder.model.3.1.model.0.conv1.weight": tok.encoder.down[1].res.blocks[0].conv1.weight,
        "encoder.model.4.bias": tok.encoder.output.bias,
        "decoder.model.0.weight": tok.decoder.input.weight,
        "decoder.model.2.0.model.2.conv2.weight": tok.decoder.up[0].res.blocks[2].conv2.weight,
        "decoder.model.3.2.weight": tok.decoder.up[1].conv.weight,
        "decoder.model.4.weight": tok.decoder.post.weight,
        "decoder.model.6.bias": tok.decoder.output.bias,
        "pc_encoder.codebook.weight": tok.pose_encoder.codebook.weight,
        "rvq.layers.5.codebook": tok.rvq.stages[5].codebook,
        "rvq.layers.3.attn.to_k.bias": tok.rvq.stages[3].to_k.bias,
        "rvq.layers.0.attn.norm_q.weight": tok.rvq.stages[0].norm_q.weight,
    }
    for key, param in pairs.items():
        assert torch.equal(sd[key], param.detach()), key
    # block 0 of each stage has the largest dilation (9, 3, 1: reversed), as the official Resnet1D
    assert [b.conv1.dilation[0] for b in tok.encoder.down[0].res.blocks] == [9, 3, 1]
    assert [b.conv1.dilation[0] for b in tok.decoder.up[1].res.blocks] == [9, 3, 1]
    assert all(bool(s.initialized) for s in tok.rvq.stages)  # trained codebooks are not re-initialised


def test_shapes_alone_give_the_config_and_como_decoders_load(tmp_path):
    sd = official_layout(width=8, stages=2, k=4, depth=2)
    tok = load_official_tokenizer(_bundle(tmp_path, sd))
    assert (tok.config.width, tok.config.num_stages, tok.config.codebook_size, tok.config.depth) == (8, 2, 4, 2)
    como = {k: v for k, v in official_layout(width=8, stages=0).items() if k.startswith("decoder.")}
    como["codebook.weight"] = torch.randn(392, 8)
    (tmp_path / "como").mkdir()
    tok = load_official_tokenizer(_bundle(tmp_path / "como", como))
    assert tok.config.backend == "como" and tok.encoder is None
    assert torch.equal(tok.pose_encoder.codebook.weight.detach(), como["codebook.weight"])


def test_unknown_keys_and_unsafe_files_are_refused(tmp_path):
    sd = official_layout(width=8, stages=1, k=4, depth=1)
    sd["something.else"] = torch.zeros(1)
    with pytest.raises(InputError, match="something.else"):
        load_official_tokenizer(_bundle(tmp_path, sd))

    # an arbitrary pickled object: weights_only loading must refuse it
    torch.save({"net": argparse.Namespace(a=1)}, tmp_path / "net_best_fid.pth")
    with pytest.raises(InputError, match="weights-only"):
        load_official_tokenizer(tmp_path)
    with pytest.raises(InputError, match="residual ratio"):
        load_official_tokenizer(_bundle(tmp_path, official_layout(width=8, stages=1, k=4, depth=1),
                                        {"rvq_residual_ratio": 0.5}))
