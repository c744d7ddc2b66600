"""RTMCT: Reference Trajectory-based Multi-Class Transformer (paper, section Trajectory Prediction).

Per agent: the normalised history is concatenated with each of the 49 learned reference trajectories of its class and
encoded by a class-specific linear layer into 49 mode tokens ``(B, 49, d)``. Neighbours (reciprocal-transformed) are
encoded by a linear layer of their own class ``(B, K, d)``. A shared 2-layer post-LN transformer decoder runs
self-attention over the mode tokens and masked cross-attention to the neighbours; class-specific heads give one
trajectory (absolute positions in the normalised frame) and one score per mode, softmax over modes.

One deviation: a learned "no neighbour" memory token is always appended to the neighbours, so that an agent alone in
the scene attends to something (a fully masked attention row would be NaN). It carries no position information.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from perception.prediction.config import RTMCTConfig
from perception.prediction.preprocess import reciprocal
from perception.prediction.references import reference_trajectories


class ClassLinear(nn.Module):
    """One linear layer per class, applied to a batch of mixed classes by gathering the weights.

    x (B, ..., in), cls (B,) or (B, ...) matching x's leading dims -> (B, ..., out).
    """

    def __init__(self, num_classes: int, in_dim: int, out_dim: int):
        super().__init__()
        layers = [nn.Linear(in_dim, out_dim) for _ in range(num_classes)]  # nn.Linear's initialisation
        self.weight = nn.Parameter(torch.stack([lin.weight.detach().t() for lin in layers]))  # (C, in, out)
        self.bias = nn.Parameter(torch.stack([lin.bias.detach() for lin in layers]))  # (C, out)

    def forward(self, x: torch.Tensor, cls: torch.Tensor) -> torch.Tensor:
        if self.weight.shape[0] == 1:
            return x @ self.weight[0] + self.bias[0]
        lead = cls.shape
        rows = x.shape[len(lead) : -1].numel()
        xf = x.reshape(lead.numel(), rows, x.shape[-1])  # (N, R, in): N class-labelled rows of R vectors each
        cf = cls.reshape(-1)
        C, n_in, n_out = self.weight.shape
        if rows == 1:  # one vector per label: all classes in one matmul, then pick (cheaper than gathering W)
            w_all = self.weight.transpose(0, 1).reshape(n_in, C * n_out)  # (in, C out)
            every = xf[:, 0] @ w_all + self.bias.reshape(-1)  # (N, C out)
            out = every.reshape(-1, C, n_out)[torch.arange(len(cf), device=cf.device), cf]  # (N, out)
            return out.reshape(*x.shape[:-1], n_out)
        out = torch.bmm(xf, self.weight[cf]) + self.bias[cf][:, None, :]  # (N, R, out)
        return out.reshape(*x.shape[:-1], n_out)

    def forward_reference(self, x: torch.Tensor, cls: torch.Tensor) -> torch.Tensor:
        """Readable per-class loop, equal to :meth:`forward`."""
        out = x.new_zeros(*x.shape[:-1], self.weight.shape[-1])
        for c in range(self.weight.shape[0]):
            sel = cls == c
            out[sel] = x[sel] @ self.weight[c] + self.bias[c]
        return out


class RTMCT(nn.Module):
    def __init__(self, cfg: RTMCTConfig):
        super().__init__()
        self.cfg = cfg
        C, n, d = cfg.num_classes, cfg.num_modes, cfg.d_model
        self.references = nn.Parameter(torch.from_numpy(reference_trajectories(cfg)))  # (C, n, T_pred, 2)
        self.self_encoder = ClassLinear(C, self.obs_features + 2 * cfg.pred_len, d)
        self.neighbor_encoder = ClassLinear(C + 1, 2 * cfg.obs_len, d)  # + the robot
        self.null_neighbor = nn.Parameter(torch.zeros(1, 1, d))
        layer = nn.TransformerDecoderLayer(
            d, cfg.num_heads, cfg.ffn_dim, cfg.dropout, batch_first=True, norm_first=False
        )
        self.decoder = nn.TransformerDecoder(layer, cfg.num_layers)
        self.traj_head = ClassLinear(C, d, 2 * cfg.pred_len)
        if cfg.zero_init_offsets and cfg.residual:
            nn.init.zeros_(self.traj_head.weight)
            nn.init.zeros_(self.traj_head.bias)
        self.score_head = ClassLinear(C, d, 1)
        self.num_modes = n
        self.register_buffer("class_scale", torch.tensor(cfg.speed_scale, dtype=torch.float32), persistent=False)
        floor = cfg.speed_floor if cfg.anchor else (1.0,) * C
        self.register_buffer("speed_floor", torch.tensor(floor, dtype=torch.float32), persistent=False)

    @property
    def obs_features(self) -> int:
        """Width of the history block of the self encoder's input: the positions (+ the anchor speed)."""
        return 2 * self.cfg.obs_len + (1 if self.cfg.anchor else 0)

    def forward(
        self, obs: torch.Tensor, cls: torch.Tensor, nbr: torch.Tensor, nbr_cls: torch.Tensor, nbr_mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """obs (B, T_obs, 2), cls (B,), nbr (B, K, T_obs, 2), nbr_cls (B, K), nbr_mask (B, K) bool.

        Returns trajs (B, n, T_pred, 2) in the normalised frame and scores (B, n) summing to 1. In training mode this is
        :meth:`forward_reference` (with its dropout); in eval mode the equal, faster :meth:`forward_fast`.
        """
        if self.training:
            return self.forward_reference(obs, cls, nbr, nbr_cls, nbr_mask)
        return self.forward_fast(obs, cls, nbr, nbr_cls, nbr_mask)

    def forward_reference(
        self, obs: torch.Tensor, cls: torch.Tensor, nbr: torch.Tensor, nbr_cls: torch.Tensor, nbr_mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The readable forward pass with ``nn.TransformerDecoder``; arguments and results as :meth:`forward`."""
        B, n, T = obs.shape[0], self.num_modes, self.cfg.pred_len
        frame = self.agent_frame(obs, cls) if self.cfg.anchor else None
        if frame is not None:
            nbr = turn_neighbors(nbr, frame[1], self.cfg.sentinel)
        queries = self.encode_self(obs, cls, frame)  # (B, n, d)
        memory = self.encode_neighbors(nbr, nbr_cls)  # (B, 1 + K, d)
        pad = torch.cat([nbr_mask.new_zeros(B, 1), ~nbr_mask], dim=1)  # (B, 1 + K) True = ignore
        out = self.decoder(queries, memory, memory_key_padding_mask=pad)  # (B, n, d)
        trajs = self.head_to_trajectories(
            self.traj_head(out, cls).reshape(B, n, T, 2), self.references[cls], cls, frame
        )
        scores = self.score_head(out, cls).squeeze(-1).softmax(dim=-1)  # (B, n)
        return trajs, scores

    def agent_frame(self, obs: torch.Tensor, cls: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The anchor of every agent (``cfg.anchor``): obs (B, T_obs, 2) normalised -> scale (B,) metres per frame,
        rot (B, 2, 2) turning the references' heading (-x) onto the agent's last displacement (``x = R u``).

        scale is the last displacement's length, at least the class's ``speed_floor``; an agent slower than half its
        floor keeps the paper's frame (the direction of a near-zero displacement is noise).
        """
        v = obs[:, -1] - obs[:, -2]  # (B, 2) last displacement
        speed = v.norm(dim=-1)  # (B,)
        floor = self.speed_floor.index_select(0, cls)  # (B,)
        turn = speed >= 0.5 * floor
        safe = torch.where(turn, speed, torch.ones_like(speed))
        c = torch.where(turn, -v[:, 0] / safe, torch.ones_like(speed))
        s = torch.where(turn, -v[:, 1] / safe, torch.zeros_like(speed))
        rot = torch.stack([torch.stack([c, -s], dim=-1), torch.stack([s, c], dim=-1)], dim=-2)  # (B, 2, 2)
        return torch.maximum(speed, floor), rot

    def agent_references(self, obs: torch.Tensor, cls: torch.Tensor) -> torch.Tensor:
        """Every agent's references in its normalised frame: (B, n, T_pred, 2) (anchored with ``cfg.anchor``)."""
        refs = self.references[cls]  # (B, n, T_pred, 2)
        if not self.cfg.anchor:
            return refs
        scale, rot = self.agent_frame(obs, cls)
        return (refs @ rot.transpose(1, 2)[:, None]) * scale[:, None, None, None]

    def head_to_trajectories(
        self, head: torch.Tensor, refs: torch.Tensor, cls: torch.Tensor, frame=None
    ) -> torch.Tensor:
        """Trajectory head output (B, m, T_pred, 2) of m modes, refs (B, m, T_pred, 2) the class references of those
        modes -> trajectories in the normalised frame: offsets from the references (``residual``), in units of the
        class scale (``scale_inputs``) or of the agent's anchor (``frame`` from :meth:`agent_frame`), turned back from
        the anchor's heading."""
        if frame is not None:
            scale, rot = frame
            u = head + refs if self.cfg.residual else head  # (B, m, T, 2) anchored units
            B, m, T, _ = u.shape
            turned = torch.bmm(u.reshape(B, m * T, 2), rot.transpose(1, 2)).reshape(B, m, T, 2)  # x = R u per row
            return turned.mul_(scale[:, None, None, None])
        if self.cfg.scale_inputs:
            head = head * self.class_scale[cls][:, None, None, None]
        return head + refs if self.cfg.residual else head

    def forward_fast(
        self,
        obs: torch.Tensor,
        cls: torch.Tensor,
        nbr: torch.Tensor,
        nbr_cls: torch.Tensor,
        nbr_mask: torch.Tensor,
        top_k: int | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Inference forward pass, equal to :meth:`forward_reference` in eval mode (no dropout); same arguments.

        ``top_k``: only the k highest-scoring modes, highest first: trajs (B, k, T_pred, 2) and their scores (B, k)
        (softmax over all modes, not renormalised), as ``scores.topk(k)`` of the full output; the trajectory head then
        runs on those k modes only.

        What makes it fast on the CPU: the decoder layers are written out, the self-attention with
        ``scaled_dot_product_attention`` (:func:`_self_attention`), the cross-attention to the few neighbours with the
        query and output projections folded into the keys and values (:func:`_cross_attention`); the neighbour encoder
        is one matmul for all classes. Trailing empty neighbour slots can be cut by the caller without changing the
        result (``build_agent_batch(compact=True)``).
        """
        B, n, T = obs.shape[0], self.num_modes, self.cfg.pred_len
        frame = self.agent_frame(obs, cls) if self.cfg.anchor else None
        if frame is not None:
            nbr = turn_neighbors(nbr, frame[1], self.cfg.sentinel)
        obs_part, ref_part = self._encode_self_parts(obs, cls, frame)  # (B, 1, d), (C, n, d)
        x = ref_part.index_select(0, cls).add_(obs_part)  # (B, n, d) the mode tokens, as encode_self
        # the first layer's projections from the same split: (reference part W^T)[cls] + obs part W^T = x W^T,
        # C n rows through the matmul instead of B n
        w_in = self.decoder.layers[0].self_attn.in_proj_weight.t()  # (d, 3 d)
        proj = (ref_part @ w_in).index_select(0, cls).add_(obs_part @ w_in)  # (B, n, 3 d)
        memory = self.encode_neighbors(nbr, nbr_cls)  # (B, 1 + K, d)
        attend = torch.cat([nbr_mask.new_ones(B, 1), nbr_mask], dim=1)  # (B, 1 + K) True = attend
        for layer in self.decoder.layers:
            # residual adds in place on the fresh sub-layer outputs: fewer large allocations
            x = layer.norm1(_self_attention(layer.self_attn, x, proj).add_(x))
            proj = None
            x = layer.norm2(_cross_attention(layer.multihead_attn, x, memory, attend).add_(x))
            x = layer.norm3(layer.linear2(layer.linear1(x).relu_()).add_(x))
        if self.decoder.norm is not None:
            x = self.decoder.norm(x)
        # index_select: the per-agent picks of class weights (advanced indexing is ~4x slower on the CPU)
        w_s, b_s = self.score_head.weight.index_select(0, cls), self.score_head.bias.index_select(0, cls)
        scores = torch.baddbmm(b_s[:, None, :], x, w_s).reshape(B, n).softmax(dim=-1)  # (B, n)
        refs = self.references.index_select(0, cls)  # (B, n, T_pred, 2)
        if top_k is not None:
            scores, order = scores.topk(top_k, dim=1)  # (B, k) highest first
            x = torch.gather(x, 1, order[:, :, None].expand(-1, -1, x.shape[-1]))  # (B, k, d)
            refs = refs[torch.arange(B, device=cls.device)[:, None], order]  # (B, k, T_pred, 2)
        m = x.shape[1]
        w_t, b_t = self.traj_head.weight.index_select(0, cls), self.traj_head.bias.index_select(0, cls)
        head = torch.baddbmm(b_t[:, None, :], x, w_t)  # (B, m, 2 T_pred)
        return self.head_to_trajectories(head.reshape(B, m, T, 2), refs, cls, frame), scores

    def encode_neighbors(self, nbr: torch.Tensor, nbr_cls: torch.Tensor) -> torch.Tensor:
        """Neighbour memory: nbr (B, K, T_obs, 2), nbr_cls (B, K) -> (B, 1 + K, d), the "no neighbour" token first."""
        B, K = nbr_cls.shape
        rec = reciprocal(nbr)  # (B, K, T_obs, 2)
        if self.cfg.reciprocal_max > 0:
            rec = rec.clamp(-self.cfg.reciprocal_max, self.cfg.reciprocal_max)
        memory = self.neighbor_encoder(rec.reshape(B, K, 1, 2 * self.cfg.obs_len), nbr_cls)  # (B, K, 1, d)
        return torch.cat([self.null_neighbor.expand(B, 1, -1), memory.reshape(B, K, self.cfg.d_model)], dim=1)

    def _obs_block(self, obs: torch.Tensor, cls: torch.Tensor, frame=None) -> torch.Tensor:
        """The history part of the self encoder's input: obs (B, T_obs, 2) -> (B, obs_features).

        Anchored (``cfg.anchor``; ``frame`` from :meth:`agent_frame`, computed when None): the history turned into the
        anchor's heading and divided by its scale, then the scale over the class speed scale; with ``scale_inputs``:
        divided by the class scale; otherwise as is."""
        B = obs.shape[0]
        if self.cfg.anchor:
            scale, rot = self.agent_frame(obs, cls) if frame is None else frame
            unit = (obs @ rot).reshape(B, -1) / scale[:, None]  # u = R^T x, per row
            return torch.cat([unit, (scale / self.class_scale.index_select(0, cls))[:, None]], dim=1)
        if self.cfg.scale_inputs:
            obs = obs / self.class_scale[cls][:, None, None]
        return obs.reshape(B, -1)

    def _ref_block(self) -> torch.Tensor:
        """The reference part of the self encoder's input, per class: (C, n, 2 T_pred)."""
        refs = self.references
        if self.cfg.scale_inputs:
            refs = refs / self.class_scale[:, None, None, None]
        return refs.flatten(2)

    def _encode_self_parts(self, obs: torch.Tensor, cls: torch.Tensor, frame=None) -> tuple[torch.Tensor, torch.Tensor]:
        """The two blocks of the self encoder: obs (B, T_obs, 2) -> obs part (B, 1, d), reference part (C, n, d)."""
        B, split = obs.shape[0], self.obs_features
        w, b = self.self_encoder.weight, self.self_encoder.bias  # (C, in, d), (C, d)
        ref_part = self._ref_block() @ w[:, split:] + b[:, None]  # (C, n, d)
        w_obs = w[:, :split].index_select(0, cls)  # (B, split, d)
        obs_part = torch.bmm(self._obs_block(obs, cls, frame).reshape(B, 1, split), w_obs)  # (B, 1, d)
        return obs_part, ref_part

    def encode_self(self, obs: torch.Tensor, cls: torch.Tensor, frame=None) -> torch.Tensor:
        """The class-specific linear layer on [obs || reference] for every mode: (B, T_obs, 2) -> (B, n, d).

        Computed as ``obs @ W_obs + (reference @ W_ref + b)``: the linear layer on a concatenation split into its two
        blocks, so the reference part is computed once per class, not once per agent and mode (equal to
        :meth:`encode_self_reference`). ``frame``: the anchor from :meth:`agent_frame` (``cfg.anchor``).
        """
        obs_part, ref_part = self._encode_self_parts(obs, cls, frame)  # (B, 1, d), (C, n, d)
        return obs_part + ref_part[cls]

    def encode_self_reference(self, obs: torch.Tensor, cls: torch.Tensor, frame=None) -> torch.Tensor:
        """Readable version of :meth:`encode_self`: concatenate, then apply the class's linear layer."""
        B, n = obs.shape[0], self.num_modes
        hist = self._obs_block(obs, cls, frame)  # (B, obs_features)
        x = torch.cat([hist[:, None].expand(B, n, -1), self._ref_block()[cls]], dim=-1)  # (B, n, in)
        return self.self_encoder(x, cls)


def turn_neighbors(nbr: torch.Tensor, rot: torch.Tensor, sentinel: float) -> torch.Tensor:
    """Neighbour positions (B, K, T_obs, 2) into the agents' anchor headings (``u = R^T x``); sentinels stay."""
    B, K, T, _ = nbr.shape
    missing = nbr.abs() >= sentinel / 2
    return torch.where(missing, nbr, torch.bmm(nbr.reshape(B, K * T, 2), rot).reshape(B, K, T, 2))


MASKED_SCORE = -1e9  # attention score bias of a masked neighbour slot in the folded cross-attention


def _self_attention(mha: nn.MultiheadAttention, x: torch.Tensor, proj: torch.Tensor | None = None) -> torch.Tensor:
    """``mha(x, x, x)`` with ``scaled_dot_product_attention``: x (B, n, d) -> (B, n, d).

    The projection biases are moved where they cost least: the key bias adds q . b_k to all scores of a query, which
    the softmax cancels; the value bias passes through the attention unchanged (its rows sum to 1), so it joins the
    output bias as Wo b_v; only the query bias is added (same result up to float rounding). ``proj``: x's query, key
    and value projections without bias (B, n, 3 d) when the caller has them (the first layer, from the split encoder).
    """
    B, n, d = x.shape
    H = mha.num_heads
    b_q, _, b_v = mha.in_proj_bias.chunk(3)
    if proj is None:
        proj = x.reshape(B * n, d) @ mha.in_proj_weight.t()  # no bias: no bias copy
    qkv = proj.reshape(B, n, 3, H, d // H)
    q, k, v = qkv.permute(2, 0, 3, 1, 4).unbind(0)  # (B, H, n, d / H) each
    q = q + b_q.reshape(H, 1, d // H)
    out = F.scaled_dot_product_attention(q, k, v)  # (B, H, n, d / H)
    out = out.transpose(1, 2).reshape(B * n, d)  # heads concatenated
    return torch.addmm(mha.out_proj.bias + mha.out_proj.weight @ b_v, out, mha.out_proj.weight.t()).reshape(B, n, d)


def _cross_attention(mha: nn.MultiheadAttention, x: torch.Tensor, memory: torch.Tensor, attend: torch.Tensor):
    """``mha(x, memory, memory, key_padding_mask=~attend)`` for many queries and few keys: x (B, n, d), memory
    (B, L, d), attend (B, L) bool True = attend -> (B, n, d).

    With head h's blocks Wq_h (hd, d), bq_h, Wo_h (d, hd) and its keys / values k_hl, v_hl (hd,):
    score_hl = (Wq_h x + bq_h) . k_hl / sqrt(hd) = x . (Wq_h^T k_hl) / sqrt(hd) + bq_h . k_hl / sqrt(hd), and the
    output Wo (concat_h sum_l p_hl v_hl) + bo = sum_hl p_hl (Wo_h v_hl) + bo. So the H L keys are mapped into the token
    space once per agent (L << n rows), and the attention is two batched matmuls over all heads at once, without the
    per-token query and output projections (same result up to float rounding).

    The scores are laid out (B, H, L, n), so the softmax over the L keys reduces over a middle axis, vectorised along
    the n tokens (a reduction over a last axis of ~10 slots is not). A masked key gets a -1e9 bias instead of -inf and
    the shifted scores are clamped at -80 before the exponential: torch's vectorised exp falls back to a slow path for
    arguments that underflow (-inf included), ~10x slower. exp(-80) ~ 2e-35 of the largest weight (1) is what a
    masked key still receives: equal to the masked softmax in float32. Faster than ``nn.MultiheadAttention`` at every
    slot count measured (d_model 32, 1 thread): 50 agents and 7 slots 0.31 vs 1.20 ms, 100 agents and 17 slots 1.55
    vs 1.58 ms, 25 slots 2.2 vs 7.9 ms.
    """
    B, n, d = x.shape
    L, H = memory.shape[1], mha.num_heads
    hd = d // H
    scale = hd**-0.5
    w_q, b_q = mha.in_proj_weight[:d].reshape(H, hd, d), mha.in_proj_bias[:d].reshape(H, hd)
    kv = F.linear(memory, mha.in_proj_weight[d:], mha.in_proj_bias[d:]).reshape(B, L, 2, H, hd)
    k, v = kv.transpose(1, 3).unbind(2)  # (B, H, L, hd) each
    # matmuls broadcast over the heads (as einsums: keys "hei,bhle->bhli", values "ohe,bhle->bhlo")
    keys = (k @ (w_q * scale)).reshape(B, H * L, d)  # (B, H L, d) keys in token space
    bias = (k @ (b_q * scale)[:, :, None]).reshape(B, H, L)  # the query bias' part of the scores
    bias = bias.masked_fill(~attend[:, None, :], MASKED_SCORE).reshape(B, H * L, 1)
    values = (v @ mha.out_proj.weight.reshape(d, H, hd).permute(1, 2, 0)).reshape(B, H * L, d)  # (B, H L, d)
    scores = torch.baddbmm(bias, keys, x.transpose(1, 2)).reshape(B, H, L, n)  # (B, H, L, n)
    # the null token is never masked: the max is a real score
    p = (scores - scores.amax(dim=2, keepdim=True)).clamp_min_(-80.0).exp_()
    p = p.div_(p.sum(dim=2, keepdim=True))  # (B, H, L, n) attention of each head
    return torch.baddbmm(mha.out_proj.bias, p.reshape(B, H * L, n).transpose(1, 2), values)  # (B, n, d)


def winner_modes(references: torch.Tensor, cls: torch.Tensor, fut: torch.Tensor) -> torch.Tensor:
    """Index of the reference (of each sample's class) with the lowest ADE to the ground truth. fut (B, T_pred, 2)."""
    return _closest(references.detach()[cls], fut)


def _closest(trajs: torch.Tensor, fut: torch.Tensor) -> torch.Tensor:
    """trajs (B, n, T, 2), fut (B, T, 2) -> (B,) index of the trajectory with the lowest ADE."""
    return (trajs - fut[:, None]).norm(dim=-1).mean(dim=-1).argmin(dim=-1)


def rtmct_loss(
    model: RTMCT,
    trajs: torch.Tensor,
    scores: torch.Tensor,
    cls: torch.Tensor,
    fut: torch.Tensor,
    obs: torch.Tensor | None = None,
) -> tuple[torch.Tensor, dict[str, float]]:
    """Winner-take-all loss: SmoothL1(pred_winner, GT) + BCE(score_winner, 1), averaged per class, summed over classes.

    The winner is chosen by the *reference* ADE (paper Eq. 1), or by the prediction's with ``winner_by_prediction``;
    ``score_by_prediction`` trains the score of the mode whose prediction is closest instead (regression unchanged).
    Anchored references (``cfg.anchor``) depend on the history: pass ``obs`` (B, T_obs, 2).
    """
    if model.cfg.winner_by_prediction:
        win = _closest(trajs.detach(), fut)  # (B,)
    elif model.cfg.anchor:
        if obs is None:
            raise ValueError(f"rtmct_loss: config {model.cfg.name!r} anchors its references: obs is required")
        win = _closest(model.agent_references(obs, cls).detach(), fut)
    else:
        win = winner_modes(model.references, cls, fut)  # (B,)
    idx = torch.arange(len(cls), device=cls.device)
    beta = model.cfg.smooth_l1_beta
    reg = F.smooth_l1_loss(trajs[idx, win], fut, reduction="none", beta=beta).mean(dim=(1, 2))  # (B,)
    # the scores are a softmax over the modes: BCE(p_target, 1) = -log p_target is the cross-entropy over the modes
    target = _closest(trajs.detach(), fut) if model.cfg.score_by_prediction else win  # (B,)
    score = F.binary_cross_entropy(scores[idx, target].clamp(1e-6, 1.0), torch.ones_like(reg), reduction="none")
    total = trajs.new_zeros(())
    parts: dict[str, float] = {}
    for c in torch.unique(cls).tolist():
        sel = cls == c
        total = total + reg[sel].mean() + score[sel].mean()
    parts["reg"] = float(reg.detach().mean())
    parts["score"] = float(score.detach().mean())
    return total, parts
