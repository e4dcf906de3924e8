"""The pose-guided RVQ tokenizer (paper Sec. III-A–E, eqs. 2–7, 12–16; official code) and CoMo (official code).

Data flow for a motion M (B, T, F) (normalised features) and its pose codes Z (B, T′, P), T′ = T / 4:

    ẑ = Z·𝐂                          pose latent (eq. 2)                        (B, T′, D)
    h = ℰ(M)                         motion latent                              (B, T′, D)
    r⁽¹⁾ = h − sg(ẑ)                 initial residual
    R̂ = Σ_s r̂⁽ˢ⁾ = RVQ(r⁽¹⁾)        S attention stages (eq. 3–6)
    𝐅 = ẑ + R̂                        fused latent (eq. 7); 𝐅 = ẑ on residual-dropout steps (Sec. III-E)
    M̂ = 𝒟(𝐅)                                                                    (B, T, F)

CoMo is the same class with ``num_stages = 0``: no motion encoder, no RVQ, 𝐅 = ẑ — one code path, two configs.

Loss (official code, the code is followed; the paper's eq. 16 has unit weights and plain L1):
``recon(M̂, M) + ric_weight · recon on the RIC joint slice + rvq_weight · L_rvq + γ · L_ent``, the last
two only on steps that keep the residual; ``root_weight`` (0 in the paper's recipe) adds the same on the root
slice 0:4, which alone says where the body travels.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields, replace
from typing import NamedTuple

import torch
from torch import nn
from torch.nn import functional as fn

from pgr2m.errors import InputError
from pgr2m.model.motion_codec import CodecConfig, MotionDecoder, MotionEncoder
from pgr2m.model.pose_code_encoder import NUM_POSE_CODES, PoseCodeEncoder
from pgr2m.model.quantize import QuantizerConfig, ResidualQuantizer

__all__ = ["TokenizerConfig", "TokenizerCodes", "TokenizerOutput", "Tokenizer", "CONFIGS", "tokenizer_config",
           "BACKENDS", "CHECKPOINT_KIND"]

CHECKPOINT_KIND = "tokenizer"
BACKENDS = ("pgr2m", "como")


@dataclass(frozen=True)
class TokenizerConfig:
    """Tokenizer architecture and loss weights; defaults are the paper / released recipe (``paper``)."""

    # "pgr2m" (pose + residual codes) or "como" (pose codes only, num_stages must be 0)
    backend: str = "pgr2m"
    feature_dim: int = 263  # F: HumanML3D features (paper Sec. IV-A)
    num_pose_codes: int = NUM_POSE_CODES  # P = 392 pose codes over 70 categories (paper Sec. IV-B)
    width: int = 512  # D = D_c = 512 for pose codes, residual codes and the CNN (paper Sec. IV-B)
    down_t: int = 2  # ×4 temporal downsampling, stride l = 4 (paper Sec. IV-B)
    depth: int = 3  # residual blocks per CNN stage (code, T2M-GPT)
    dilation_growth: int = 3  # dilations 9, 3, 1 (code, T2M-GPT)
    num_stages: int = 6  # S = 6 RVQ stages (paper Sec. IV-B); 0 for CoMo
    codebook_size: int = 512  # K = 512 residual codes per stage (paper Sec. IV-B)
    beta: float = 0.25  # β (paper Sec. IV-B, eq. 13)
    entropy_weight: float = 0.01  # γ (paper Sec. IV-B, eq. 15)
    entropy_temperature: float = 0.01  # logits / 0.01 in the entropy (code only; official code)
    # weight of L_rvq: code 0.02, paper eq. 16 writes 1 — code followed (official code); measured on `small`:
    # weight 1 gives 1.2 mm lower test MPJPE but reconstruction FID 0.377 vs 0.304 (default model card)
    rvq_weight: float = 0.02
    residual_dropout: float = 0.1  # τ: P(pose-only step), drawn once per step (paper Sec. III-E, IV-B)
    quantize_dropout_prob: float = 0.2  # code only (official code); the paper does not mention it
    quantize_dropout_cutoff: int = 0  # code: keep stages 0..k, k ~ U{0..S−1}
    # paper eq. 12 says L1; the author's runs used SmoothL1 (official code)
    recon_loss: str = "smooth_l1"
    ric_weight: float = 0.5  # extra weight on the RIC joint-position slice 4:4+3(J−1) (official code)
    # extra weight on the root slice 0:4 (yaw velocity, planar velocity, height). Not in the paper or the
    # official code (0 there): 4 of 263 features carry where the body travels, and without it the decoder
    # walks rare backward / sideways clips forward (default model card, "Where the backward …")
    root_weight: float = 0.0
    detach_pose_latent: bool = True  # r⁽¹⁾ = h − sg(ẑ) (paper Sec. III-D; code --detach-p-latent)
    # ours (0 in the paper and the official code: the decoder's convolutions see zero padding at both ends):
    # decode as if the first and the last latent frames were held this many frames longer, then cut the frames
    # they made; a decoder trained so (`train tokenizer --edge-tokens k --decoder-only`) does not jerk at the
    # motion's ends (docs/cleanup.md, "The ends of a motion")
    edge_tokens: int = 0

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise InputError(f"tokenizer backend {self.backend!r} is unknown; "
                             f"expected one of {list(BACKENDS)}")
        if self.backend == "como" and self.num_stages != 0:
            raise InputError("the CoMo backend has no residual stages; expected num_stages = 0")
        if self.backend == "pgr2m" and self.num_stages < 1:
            raise InputError("the PGR2M backend needs at least one residual stage (num_stages >= 1)")
        if self.recon_loss not in ("smooth_l1", "l1", "mse"):
            raise InputError(f"recon_loss {self.recon_loss!r} is unknown; expected smooth_l1, l1 or mse")
        if self.root_weight < 0 or self.ric_weight < 0:
            raise InputError(f"loss weights must be ≥ 0; got ric_weight {self.ric_weight}, "
                             f"root_weight {self.root_weight}")
        if (self.feature_dim + 1) % 12:
            raise InputError(f"feature_dim {self.feature_dim} is not 12·J − 1 for a joint count J")
        if self.edge_tokens < 0:
            raise InputError(f"edge_tokens must be ≥ 0; got {self.edge_tokens}")
        for name, lo, hi in (("width", 1, 8192), ("depth", 1, 64), ("dilation_growth", 1, 16), ("down_t", 0, 6),
                             ("codebook_size", 2, 2**20), ("edge_tokens", 0, 4096), ("feature_dim", 11, 10**5)):
            v = getattr(self, name)                     # a config.json edited by hand (an audit: growth 0, 10**6)
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise InputError(f"TokenizerConfig.{name} must be a whole number from {lo} to {hi}; got {v!r}")
        for name in ("residual_dropout", "quantize_dropout_prob"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 <= v <= 1.0):
                raise InputError(f"TokenizerConfig.{name} must be a probability in [0, 1]; got {v!r}")

    @property
    def factor(self) -> int:
        """Temporal downsampling T / T′ (4)."""
        return 2 ** self.down_t

    @property
    def num_joints(self) -> int:
        """Number of joints J, from F = 12J − 1."""
        return (self.feature_dim + 1) // 12

    def codec(self) -> CodecConfig:
        """Config of the motion encoder and decoder."""
        return CodecConfig(self.feature_dim, self.width, self.down_t, self.depth, self.dilation_growth)

    def quantizer(self) -> QuantizerConfig:
        """Config of the residual quantizer."""
        return QuantizerConfig(self.width, self.num_stages, self.codebook_size, self.beta,
                               self.entropy_temperature, self.quantize_dropout_prob,
                               self.quantize_dropout_cutoff)

    def as_backend(self, backend: str) -> TokenizerConfig:
        """Return the same sizes for the other backend (CoMo: S = 0)."""
        if backend == "como":
            return replace(self, backend="como", num_stages=0)
        if backend == "pgr2m":
            stages = self.num_stages or TokenizerConfig.num_stages
            return replace(self, backend="pgr2m", num_stages=stages)
        raise InputError(f"tokenizer backend {backend!r} is unknown; expected one of {list(BACKENDS)}")


#: named configs. ``paper``: the paper's sizes. ``small``: trains on a 2-core CPU in about an hour on ~2,900
#: clips (width 128, depth 2 — the benchmark in bench/bench_tokenizer.py sized it). ``tiny``: for tests.
CONFIGS: dict[str, TokenizerConfig] = {
    "paper": TokenizerConfig(),
    "small": TokenizerConfig(width=128, depth=2, num_stages=6, codebook_size=256),
    "tiny": TokenizerConfig(width=32, depth=1, num_stages=2, codebook_size=16),
}


def tokenizer_config(name: str, backend: str = "pgr2m") -> TokenizerConfig:
    """Return a named config (``paper``, ``small``, ``tiny``) for ``backend`` (``pgr2m`` or ``como``)."""
    if name not in CONFIGS:
        raise InputError(f"tokenizer config {name!r} is unknown; expected one of {sorted(CONFIGS)}")
    return CONFIGS[name].as_backend(backend)


class TokenizerCodes(NamedTuple):
    """A tokenised motion: ``pose`` (B, T′, P) multi-hot float, ``residual_indices`` (B, S, T′) int64."""

    pose: torch.Tensor
    residual_indices: torch.Tensor


class TokenizerOutput(NamedTuple):
    """A training/eval forward pass.

    ``reconstruction`` M̂ (B, T, F); ``latent`` 𝐅 (B, T′, D); ``residual_indices`` (B, S, T′) (−1 where a
    stage did not run); ``loss`` total scalar; ``recon_loss``, ``rvq_loss``, ``entropy_loss`` the unweighted
    parts;
    ``perplexity`` (S,) per-batch per stage; ``residual_dropped`` whether this step ran pose-only.
    """

    reconstruction: torch.Tensor
    latent: torch.Tensor
    residual_indices: torch.Tensor
    loss: torch.Tensor
    recon_loss: torch.Tensor
    rvq_loss: torch.Tensor
    entropy_loss: torch.Tensor
    perplexity: torch.Tensor
    residual_dropped: bool


class Tokenizer(nn.Module):
    """Motion ↔ (pose codes, residual codes). See the module docstring for the data flow."""

    def __init__(self, config: TokenizerConfig):
        super().__init__()
        if not isinstance(config, TokenizerConfig):
            raise TypeError(f"Tokenizer needs a TokenizerConfig, got {type(config).__name__}")
        self.config = config
        self._codes_frozen = False                    # freeze_codes(): only the decoder trains
        self.pose_encoder = PoseCodeEncoder(config.num_pose_codes, config.width)
        self.encoder = MotionEncoder(config.codec()) if config.num_stages > 0 else None
        self.rvq = ResidualQuantizer(config.quantizer())
        self.decoder = MotionDecoder(config.codec())

    # ------------------------------------------------------------------------------------- properties
    @property
    def num_stages(self) -> int:
        """Number of RVQ stages S (0 for CoMo)."""
        return self.config.num_stages

    @property
    def device(self) -> torch.device:
        """The device the weights are on."""
        return self.pose_encoder.codebook.weight.device

    # ----------------------------------------------------------------------------------------- checks
    def _check(self, motion: torch.Tensor | None, pose: torch.Tensor) -> None:
        c = self.config
        if pose.dim() != 3 or pose.shape[-1] != c.num_pose_codes:
            raise InputError(f"pose codes must be (B, T′, {c.num_pose_codes}), got {tuple(pose.shape)}")
        if motion is None:
            return
        if motion.dim() != 3 or motion.shape[-1] != c.feature_dim:
            raise InputError(f"motion must be (B, T, {c.feature_dim}) normalised features, "
                             f"got {tuple(motion.shape)}")
        if motion.shape[1] % c.factor or motion.shape[1] // c.factor != pose.shape[1]:
            raise InputError(f"motion has {motion.shape[1]} frames and pose codes {pose.shape[1]} latent "
                             "frames; "
                             f"expected T a multiple of {c.factor} and T′ = T / {c.factor}")
        if motion.shape[0] != pose.shape[0]:
            raise InputError(f"batch sizes differ: motion {motion.shape[0]}, pose codes {pose.shape[0]}")

    # ------------------------------------------------------------------------------------------ parts
    def pose_latent(self, pose: torch.Tensor) -> torch.Tensor:
        """ẑ = Z·𝐂: (B, T′, P) → (B, T′, D)."""
        return self.pose_encoder(pose)

    def residual_embedding(self, indices: torch.Tensor, stages: int | None = None) -> torch.Tensor:
        """Σ r̂ over the first ``stages`` stages (None = all): indices (B, S, T′) → (B, T′, D)."""
        if indices.dim() != 3 or indices.shape[1] != self.num_stages:
            raise InputError(f"residual indices must be (B, {self.num_stages}, T′), "
                             f"got {tuple(indices.shape)}")
        if bool((indices >= self.config.codebook_size).any()) or bool((indices < -1).any()):
            raise InputError(f"residual indices must lie in [0, {self.config.codebook_size}) "
                             "(or −1 for none)")
        return self.rvq.embed(indices.to(self.device), stages)

    def latent(self, pose: torch.Tensor, residual_indices: torch.Tensor | None,
               stages: int | None = None) -> torch.Tensor:
        """𝐅 = ẑ + Σ_{s<stages} r̂⁽ˢ⁾ (eq. 7): (B, T′, D)."""
        self._check(None, pose)
        z = self.pose_latent(pose.to(self.device))
        if residual_indices is None or self.num_stages == 0 or stages == 0:
            return z
        if residual_indices.shape[0] != pose.shape[0] or residual_indices.shape[-1] != pose.shape[1]:
            raise InputError(f"residual indices {tuple(residual_indices.shape)} do not match pose codes "
                             f"{tuple(pose.shape)}; expected (B, S, T′)")
        return z + self.residual_embedding(residual_indices, stages)

    # -------------------------------------------------------------------------------------------- API
    @torch.no_grad()
    def encode(self, motion: torch.Tensor, pose: torch.Tensor) -> TokenizerCodes:
        """Tokenise: motion (B, T, F) normalised, pose (B, T′, P) → :class:`TokenizerCodes`.

        All S stages run, without dropout, whatever the module's mode.
        """
        self._check(motion, pose)
        motion, pose = motion.to(self.device), pose.to(self.device).float()
        b, tl = pose.shape[:2]
        if self.num_stages == 0:
            return TokenizerCodes(pose, torch.zeros(b, 0, tl, dtype=torch.long, device=self.device))
        was_training = self.rvq.training
        self.rvq.eval()
        try:
            residual = self.encoder(motion) - self.pose_latent(pose)
            out = self.rvq(residual, active=self.num_stages)
        finally:
            self.rvq.train(was_training)
        return TokenizerCodes(pose, out.indices)

    @torch.no_grad()
    def decode(self, pose: torch.Tensor, residual_indices: torch.Tensor | None = None,
               stages: int | None = None) -> torch.Tensor:
        """Decode pose codes (B, T′, P) [+ residual indices (B, S, T′)] to a motion (B, T, F).

        The first ``stages`` residual stages are used (None: all); the ends as the config's ``edge_tokens`` says.
        """
        return self.decode_latent(self.latent(pose, residual_indices, stages))

    def decode_latent(self, latent: torch.Tensor) -> torch.Tensor:
        """Decode a latent sequence (B, T′, D) to a motion (B, T, F), T = l·T′.

        With ``edge_tokens`` k > 0 the first and last latent frames are repeated k times before the decoder and
        the k·l frames they make at each end are cut off (a latent frame is its codes' embeddings: repeating it
        is holding its codes)."""
        k = self.config.edge_tokens
        if k == 0:
            return self.decoder(latent)
        padded = torch.cat([latent[:, :1].expand(-1, k, -1), latent, latent[:, -1:].expand(-1, k, -1)], dim=1)
        out = self.decoder(padded)                                            # (B, l·(T′ + 2k), F)
        cut = k * self.config.factor
        return out[:, cut: out.shape[1] - cut]

    def freeze_codes(self) -> None:
        """Train the decoder alone: every other part keeps its weights and stays in eval mode.

        The codes of every motion are then the same as before, so Transformers trained on them stay valid."""
        self._codes_frozen = True
        for name, param in self.named_parameters():
            param.requires_grad_(name.startswith("decoder."))
        self.train(self.training)

    def train(self, mode: bool = True) -> Tokenizer:
        """Set the training mode (``nn.Module.train``); after :meth:`freeze_codes` only the decoder trains."""
        super().train(mode)
        if self._codes_frozen:
            for name, child in self.named_children():
                if name != "decoder":
                    child.eval()
        return self

    def forward(self, motion: torch.Tensor, pose: torch.Tensor,
                drop_residual: bool | None = None) -> TokenizerOutput:
        """Run a training / validation pass with losses.

        ``drop_residual``: None draws residual dropout (p = τ) in
        training mode and never in eval mode; True/False force it."""
        self._check(motion, pose)
        c = self.config
        z = self.pose_latent(pose)
        b, tl = pose.shape[:2]
        zero = z.new_zeros(())
        if drop_residual is None:
            drop_residual = (self.training and c.residual_dropout > 0
                             and float(torch.rand(())) < c.residual_dropout)
        indices = torch.full((b, c.num_stages, tl), -1, dtype=torch.long, device=z.device)
        ppl = torch.full((c.num_stages,), float("nan"))
        rvq_loss = ent_loss = zero
        if c.num_stages == 0 or drop_residual:
            latent = z  # pose-only: encoder and RVQ skipped (official code)
        else:
            h = self.encoder(motion)
            residual = h - (z.detach() if c.detach_pose_latent else z)
            rq = self.rvq(residual)
            latent = z + rq.quantized
            indices, ppl, rvq_loss, ent_loss = rq.indices, rq.perplexity, rq.loss, rq.entropy
        recon = self.decode_latent(latent)
        recon_loss = self.reconstruction_loss(recon, motion)
        loss = recon_loss + c.rvq_weight * rvq_loss + c.entropy_weight * ent_loss
        return TokenizerOutput(recon, latent, indices, loss, recon_loss, rvq_loss, ent_loss, ppl,
                               bool(drop_residual))

    def reconstruction_loss(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Loss over all F dims + ric_weight × the same on the RIC slice 4:4+3(J−1) (official code).

        With ``root_weight`` > 0, + root_weight × the same on the root slice 0:4 (pgr2m's addition)."""
        c = self.config
        loss_fn = {"smooth_l1": fn.smooth_l1_loss, "l1": fn.l1_loss, "mse": fn.mse_loss}[c.recon_loss]
        ric = slice(4, 4 + 3 * (c.num_joints - 1))
        loss = loss_fn(pred, target)
        if c.ric_weight:
            loss = loss + c.ric_weight * loss_fn(pred[..., ric], target[..., ric])
        if c.root_weight:
            loss = loss + c.root_weight * loss_fn(pred[..., :4], target[..., :4])
        return loss

    # ------------------------------------------------------------------------------------ checkpoints
    @classmethod
    def from_checkpoint(cls, folder: str | os.PathLike,
                        map_location: str | torch.device = "cpu") -> Tokenizer:
        """Build from a checkpoint folder (kind ``tokenizer``) or a run (its ``best``, else ``last``).

        The folder is one written by :func:`pgr2m.model.checkpoint.save_checkpoint`. Returned in eval mode.
        Official PGR²M bundles load through :func:`pgr2m.interop.load_tokenizer`."""
        from pgr2m.model.checkpoint import load_checkpoint, resolve_run

        return cls.from_loaded(load_checkpoint(resolve_run(folder), kind=CHECKPOINT_KIND,
                                               map_location=map_location), map_location)

    @classmethod
    def from_loaded(cls, ck, map_location: str | torch.device = "cpu") -> Tokenizer:
        """Build from an already loaded :class:`~pgr2m.model.checkpoint.Checkpoint` of kind ``tokenizer``."""
        from pgr2m.model.checkpoint import model_from_checkpoint

        if ck.kind != CHECKPOINT_KIND:
            raise InputError(f"{ck.folder}: a {ck.kind!r} checkpoint; expected a {CHECKPOINT_KIND!r} one")
        return model_from_checkpoint(ck, cls, TokenizerConfig).to(map_location).eval()

    def num_parameters(self) -> int:
        """Return the number of parameters."""
        return sum(p.numel() for p in self.parameters())


def config_fields() -> tuple[str, ...]:
    """Names of the :class:`TokenizerConfig` fields (for CLI overrides)."""
    return tuple(f.name for f in fields(TokenizerConfig))
