"""Point-cloud layers: the K+2 PointNet backbone, its pooling heads, and the SB3 features extractor.

The backbone turns an observation into K+4 feature tokens (the paper's Fig. 2):
one PointNet per task part mask (on that part's points), one on the points of no
part, one on all points, a trainable task embedding and a processed robot-state
vector. Each point carries xyz, rgb and the masks; the robot state (and, for the
discriminator, the action) is added to every point's first layer.

Three facts make the backbone cheap:

- A PointNet's first layer is linear, so ``W [p; s] = W_p p + W_s s``: the
  per-sample term ``W_s s`` is computed once and each point's row starts from it.
- A part's PointNet only runs on that part's points: the batch's points of the
  part run as one ragged batch, then each sample's features are laid out padded
  to the largest count in the batch with copies of one of them (which leave the
  max unchanged) and max-pooled.
- The max sends each channel's gradient to one point of the sample, so the
  backward (:class:`_PointNetMax`) recomputes and differentiates only the
  ``B x width`` arg-max rows, not every point: on a CPU the per-point passes are
  bound by memory traffic, and the backward then hardly costs more than a
  forward of ``width`` points per sample.

:meth:`PointCloudBackbone.forward_naive` computes the same tokens the plain way
(every PointNet on every point, with the per-sample vector concatenated, then a
masked max), and the tests hold the two equal.
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Iterator
from typing import Optional, Sequence, cast

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn
from torch.autograd.function import once_differentiable

from sb3_gasil.common.spaces import MASK_KEY, RGB_KEY, STATE_KEY, XYZ_KEY, PointCloudLayout

HEADS = ("max", "attention", "progressive")


def _point_features(obs: dict[str, th.Tensor]) -> th.Tensor:
    """Per-point input: xyz, rgb in [0, 1], masks."""
    rgb = obs[RGB_KEY].float() / 255.0
    return th.cat([obs[XYZ_KEY].float(), rgb, obs[MASK_KEY].float()], dim=-1)


def _part_rows(selected: th.Tensor, counts: th.Tensor, n_max: int) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    """Where a part's points go: its selected points as rows of one ragged batch, and a padded view of those rows.

    Returns ``flat`` (the ``(total,)`` indices of the selected points in ``selected.reshape(-1)``,
    sample by sample, in order), ``sample`` (each row's sample) and ``rows`` (``(B, n_max)``: the
    ragged row of each sample's ``j``-th point of the part, the places past its own count filled
    with the row of its first point, and with row 0 for a sample with none).

    The padding repeats a point of the part, which leaves the max unchanged: no mask on the
    ``(B, n_max, width)`` features, forward or backward.
    """
    batch, n = selected.shape
    flat = th.nonzero(selected.reshape(-1)).squeeze(1)
    sample = th.div(flat, n, rounding_mode="floor")
    first = counts.cumsum(dim=0) - counts
    place = th.arange(n_max, device=selected.device).unsqueeze(0)
    rows = first.unsqueeze(1) + th.where(place < counts.unsqueeze(1), place, 0)
    return flat, sample, rows.clamp_max(max(int(flat.numel()) - 1, 0))


def _point_input(x: th.Tensor, weight: th.Tensor, bias: Optional[th.Tensor], term: th.Tensor,
                 of_sample: th.Tensor | int) -> th.Tensor:
    """``x @ W.T + b + term[sample]``: each row starts as its sample's ``term + b``, the product added in place."""
    start = term if bias is None else term + bias
    if isinstance(of_sample, int):  # a tensor of its own, whatever the sizes (a reshape may give a view)
        out = start.new_empty(start.shape[0] * of_sample, start.shape[-1])
        out.view(start.shape[0], of_sample, -1).copy_(start.unsqueeze(1))
    else:
        out = start.index_select(0, of_sample)
    return out.addmm_(x, weight.t())


def _last_hidden(x: th.Tensor, term: Optional[th.Tensor], of_sample: th.Tensor | int, weights: Sequence[th.Tensor],
                 biases: Sequence[th.Tensor], keep: bool) -> tuple[th.Tensor, list[th.Tensor]]:
    """The rows' input to a PointNet's last layer, and (``keep``) each hidden layer's activation (after ReLU)."""
    acts: list[th.Tensor] = []
    if len(weights) == 1:
        return x, acts  # the last layer is the first: it takes the points
    h = _point_input(x, weights[0], biases[0], term, of_sample) if term is not None else th.addmm(biases[0], x, weights[0].t())
    for weight, bias in zip(weights[1:-1], biases[1:-1]):
        a = th.relu(h) if keep else h.relu_()
        if keep:
            acts.append(a)
        h = th.addmm(bias, a, weight.t())
    a = th.relu(h) if keep else h.relu_()
    if keep:
        acts.append(a)
    return a, acts


_TWICE: contextvars.ContextVar[bool] = contextvars.ContextVar("pointnet_twice_differentiable", default=False)


@contextlib.contextmanager
def twice_differentiable() -> Iterator[None]:
    """Within it, a :class:`PointNet`'s pooling runs on autograd's own graph instead of :class:`_PointNetMax`'s
    arg-max backward, so that a gradient of a gradient can be taken (a discriminator's gradient penalty)."""
    token = _TWICE.set(True)
    try:
        yield
    finally:
        _TWICE.reset(token)


class _PointNetMax(th.autograd.Function):
    """A PointNet on rows of points, max-pooled per sample, with a backward on the arg-max rows only.

    The max passes each output channel's gradient to one point of the sample, so the whole backward
    runs on ``B x width`` rows (each sample's arg-max point of each channel), recomputed from their
    inputs, rather than on every point: the same gradients as autograd's through the layers and
    ``max``, at a small part of the cost. The last layer's bias (and, for a one-layer net, the
    sample's term) is constant over a sample's points, so it is added after the max.

    ``layout`` says which rows each sample pools: an int ``n`` (each sample's ``n`` rows in turn) or
    a ``(B, m)`` tensor of rows (padded with repeats of a row of the same sample).
    """

    @staticmethod
    def forward(ctx, x: th.Tensor, term: Optional[th.Tensor], of_sample: th.Tensor | int,  # type: ignore[override]
                layout: th.Tensor | int, *params: th.Tensor) -> th.Tensor:
        weights, biases = params[0::2], params[1::2]
        pooled, rows = _pointnet_max(x, term, of_sample, layout, weights, biases, want_rows=True)
        ctx.save_for_backward(x, term, rows, *params)
        ctx.term_given = term is not None
        return pooled

    @staticmethod
    @once_differentiable
    def backward(ctx, grad: th.Tensor) -> tuple[Optional[th.Tensor], ...]:  # type: ignore[override]
        x, term, rows, *params = ctx.saved_tensors
        weights, biases = params[0::2], params[1::2]
        batch, width = grad.shape
        flat = rows.reshape(-1)  # row (b, c): sample b's arg-max point of channel c
        x_sel = x.index_select(0, flat)
        h, acts = _last_hidden(x_sel, term if ctx.term_given else None, width, weights, biases, keep=True)
        grads: list[Optional[th.Tensor]] = [None] * len(params)
        last = len(weights) - 1
        grads[2 * last] = (grad.unsqueeze(-1) * h.view(batch, width, -1)).sum(dim=0)
        grads[2 * last + 1] = grad.sum(dim=0)
        # The gradient at each row's input to the last layer: its channel's gradient times that channel's weights.
        g = (grad.unsqueeze(-1) * weights[last].unsqueeze(0)).reshape(batch * width, -1)
        grad_term = grad if last == 0 and ctx.term_given else None
        for k in range(last - 1, -1, -1):
            g = g * (acts[k] > 0)  # ReLU's gradient: where its output is positive
            inp = acts[k - 1] if k > 0 else x_sel
            grads[2 * k] = inp.t().mm(g).t()
            grads[2 * k + 1] = g.sum(dim=0)
            if k == 0 and ctx.term_given:
                grad_term = g.view(batch, width, -1).sum(dim=1)
            if k > 0 or ctx.needs_input_grad[0]:
                g = g.mm(weights[k])
        grad_x = x.new_zeros(x.shape).index_add_(0, flat, g) if ctx.needs_input_grad[0] else None
        return (grad_x, grad_term if ctx.needs_input_grad[1] else None, None, None,
                *(gr if need else None for gr, need in zip(grads, ctx.needs_input_grad[4:])))


def _pointnet_max(x: th.Tensor, term: Optional[th.Tensor], of_sample: th.Tensor | int, layout: th.Tensor | int,
                  weights: Sequence[th.Tensor], biases: Sequence[th.Tensor], want_rows: bool,
                  keep: bool = False) -> tuple[th.Tensor, Optional[th.Tensor]]:
    """Per-sample max of a PointNet's features ``(B, width)``, and (``want_rows``) the arg-max rows ``(B, width)``;
    ``keep``: the activations out of place (autograd's own backward through them)."""
    h, _ = _last_hidden(x, term, of_sample, weights, biases, keep=keep)
    feats = h.mm(weights[-1].t())
    if isinstance(layout, int):
        laid_out = feats.view(-1, layout, feats.shape[-1])
    else:
        laid_out = feats.index_select(0, layout.reshape(-1)).view(*layout.shape, feats.shape[-1])
    rows = None
    if want_rows:
        pooled, at = laid_out.max(dim=1)
        if isinstance(layout, int):
            rows = at + layout * th.arange(at.shape[0], device=at.device).unsqueeze(1)
        else:
            rows = layout.gather(1, at)
    else:
        pooled = laid_out.amax(dim=1)
    pooled = pooled + biases[-1]
    if len(weights) == 1 and term is not None:
        pooled = pooled + term
    return pooled, rows


class PointNet(nn.Module):
    """A shared per-point MLP whose first layer takes a per-sample vector too.

    :param point_dim: per-point input size
    :param sample_dim: per-sample input size (robot state, action); 0 for none
    :param hidden: widths of the hidden layers
    :param out_dim: output width (the token width)
    """

    def __init__(self, point_dim: int, sample_dim: int, hidden: Sequence[int], out_dim: int) -> None:
        super().__init__()
        widths = [*hidden, out_dim]
        self.point_in = nn.Linear(point_dim, widths[0])
        self.sample_in = nn.Linear(sample_dim, widths[0], bias=False) if sample_dim > 0 else None
        layers: list[nn.Module] = []
        for w_in, w_out in zip(widths[:-1], widths[1:]):
            layers += [nn.ReLU(), nn.Linear(w_in, w_out)]
        self.rest = nn.Sequential(*layers)

    def sample_term(self, sample: Optional[th.Tensor]) -> Optional[th.Tensor]:
        return None if self.sample_in is None or sample is None else self.sample_in(sample)

    def layers(self) -> list[nn.Linear]:
        """The linear layers in order, the first being ``point_in``."""
        return [self.point_in, *(cast(nn.Linear, m) for m in self.rest if isinstance(m, nn.Linear))]

    def pooled(self, points: th.Tensor, sample_term: Optional[th.Tensor], of_sample: th.Tensor | int,
               layout: th.Tensor | int) -> th.Tensor:
        """The per-sample max ``(B, out_dim)`` of the features of points given as rows ``(rows, point_dim)``.

        ``sample_term`` is :meth:`sample_term`'s ``(B, width)``; ``of_sample`` names each row's
        sample, or is an int ``n``: each sample's ``n`` rows in turn; ``layout`` the rows each
        sample pools, as in :class:`_PointNetMax`. With a backward to come, the arg-max rows are
        kept and the backward runs on them only.
        """
        params = [p for layer in self.layers() for p in (layer.weight, layer.bias)]
        if _TWICE.get():  # autograd's own graph: differentiable twice, at the full cost
            return _pointnet_max(points, sample_term, of_sample, layout, params[0::2], params[1::2], want_rows=False,
                                 keep=True)[0]
        if th.is_grad_enabled() and (points.requires_grad or any(p.requires_grad for p in params)
                                     or (sample_term is not None and sample_term.requires_grad)):
            return _PointNetMax.apply(points, sample_term, of_sample, layout, *params)
        return _pointnet_max(points, sample_term, of_sample, layout, params[0::2], params[1::2], want_rows=False)[0]

    def forward_concat(self, points: th.Tensor, sample: Optional[th.Tensor]) -> th.Tensor:
        """The same features, the plain way: the per-sample vector concatenated to each point."""
        if self.sample_in is None or sample is None:
            return self.rest(self.point_in(points))
        expanded = sample.unsqueeze(1).expand(-1, points.shape[1], -1)
        weight = th.cat([self.point_in.weight, self.sample_in.weight], dim=1)
        h = nn.functional.linear(th.cat([points, expanded], dim=-1), weight, self.point_in.bias)
        return self.rest(h)


class PointCloudBackbone(nn.Module):
    """K+4 feature tokens from a point-cloud observation.

    :param layout: the observation layout
    :param extra_dim: size of a per-sample input beyond the robot state (the action, for a discriminator)
    :param width: token width
    :param pointnet_hidden: hidden widths of each PointNet
    :param state_hidden: hidden widths of the robot-state MLP
    """

    def __init__(
        self,
        layout: PointCloudLayout,
        extra_dim: int = 0,
        width: int = 192,
        pointnet_hidden: Sequence[int] = (64, 128),
        state_hidden: Sequence[int] = (128,),
    ) -> None:
        super().__init__()
        self.layout = layout
        self.extra_dim = extra_dim
        self.width = width
        point_dim = 3 + 3 + layout.n_masks
        sample_dim = layout.state_dim + extra_dim
        self.pointnets = nn.ModuleList(
            PointNet(point_dim, sample_dim, pointnet_hidden, width) for _ in range(layout.n_masks + 2)
        )
        state_layers: list[nn.Module] = []
        w_in = sample_dim
        for w in state_hidden:
            state_layers += [nn.Linear(w_in, w), nn.ReLU()]
            w_in = w
        state_layers.append(nn.Linear(w_in, width))
        self.state_mlp = nn.Sequential(*state_layers)
        self.task_embedding = nn.Parameter(th.zeros(width))
        nn.init.normal_(self.task_embedding, std=0.02)

    @property
    def n_tokens(self) -> int:
        return self.layout.n_masks + 4

    @property
    def nets(self) -> list[PointNet]:
        """The K + 2 PointNets: one per part, the rest of the points, all points."""
        return [cast(PointNet, net) for net in self.pointnets]

    def _inputs(self, obs: dict[str, th.Tensor], extra: Optional[th.Tensor]) -> tuple[th.Tensor, th.Tensor, list[th.Tensor]]:
        points = _point_features(obs)
        sample = obs[STATE_KEY].float()
        if self.extra_dim:
            if extra is None:
                raise ValueError(f"this backbone takes a per-sample input of size {self.extra_dim} (the action)")
            sample = th.cat([sample, extra.float()], dim=-1)
        masks = obs[MASK_KEY] > 0.5
        part_sets = [masks[..., k] for k in range(self.layout.n_masks)]
        part_sets.append(~masks.any(dim=-1))
        return points, sample, part_sets

    def _tail_tokens(self, sample: th.Tensor) -> list[th.Tensor]:
        batch = sample.shape[0]
        return [self.task_embedding.unsqueeze(0).expand(batch, -1), self.state_mlp(sample)]

    def forward(self, obs: dict[str, th.Tensor], extra: Optional[th.Tensor] = None) -> th.Tensor:
        """Tokens ``(B, K + 4, width)``, each PointNet on its own points only.

        A part's PointNet runs on the batch's points of that part only, as one ragged batch of rows
        (:func:`_part_rows`); its features are then laid out per sample, up to the batch's largest
        count, the places past a sample's own count filled with its first point of the part, and
        max-pooled: dense work on the part's own points, and a plain max over them.
        """
        points, sample, part_sets = self._inputs(obs, extra)
        flat_points = points.reshape(-1, points.shape[-1])
        tokens = []
        for net, selected in zip(self.nets[:-1], part_sets):
            counts = selected.sum(dim=1)
            n_max = int(counts.max()) if counts.numel() else 0
            if n_max == 0:
                tokens.append(points.new_zeros(points.shape[0], self.width))
                continue
            flat, of_sample, rows = _part_rows(selected, counts, n_max)
            pooled = net.pooled(flat_points.index_select(0, flat), net.sample_term(sample), of_sample, rows)
            # A part with no points in a sample contributes a zero token.
            tokens.append(th.where((counts > 0).unsqueeze(1), pooled, 0.0))
        net = self.nets[-1]
        tokens.append(net.pooled(flat_points, net.sample_term(sample), points.shape[1], points.shape[1]))
        tokens += self._tail_tokens(sample)
        return th.stack(tokens, dim=1)

    def forward_naive(self, obs: dict[str, th.Tensor], extra: Optional[th.Tensor] = None) -> th.Tensor:
        """The same tokens, computed with every PointNet on every point and a masked max."""
        points, sample, part_sets = self._inputs(obs, extra)
        all_points = th.ones_like(part_sets[0])
        tokens = []
        for net, selected in zip(self.nets, [*part_sets, all_points]):
            feats = net.forward_concat(points, sample if net.sample_in is not None else None)
            pooled = feats.masked_fill(~selected.unsqueeze(-1), float("-inf")).amax(dim=1)
            tokens.append(th.where(th.isinf(pooled), th.zeros_like(pooled), pooled))
        tokens += self._tail_tokens(sample)
        return th.stack(tokens, dim=1)


def check_token_groups(groups: Sequence[Sequence[int]], in_dim: int) -> list[tuple[int, int]]:
    """``[start, stop)`` index ranges of a flat observation, checked to lie in it and not to overlap."""
    ranges = []
    for g in groups:
        if len(g) != 2 or not 0 <= int(g[0]) < int(g[1]) <= in_dim:
            raise ValueError(f"token group: expected [start, stop) with 0 <= start < stop <= {in_dim}, got {list(g)}")
        ranges.append((int(g[0]), int(g[1])))
    ordered = sorted(ranges)
    for (a0, a1), (b0, b1) in zip(ordered, ordered[1:]):
        if b0 < a1:
            raise ValueError(f"token groups must be disjoint: [{a0}, {a1}) and [{b0}, {b1}) overlap")
    if not ranges:
        raise ValueError("token groups: expected at least one group, got none")
    return ranges


class FlatTokenBackbone(nn.Module):
    """Tokens for flat (state) observations, so that the max-pool, attention and progressive heads
    (and so Methods II and V) also run on state observations.

    Two layouts:

    - ``groups=None``: ``n_tokens`` MLP branches, each on the whole ``[obs, extra]``;
    - ``groups=[[start, stop), ...]``: one branch per group of observation entries (robot state,
      gripper-to-handle, object geometry...), each seeing only its own entries, plus one branch on
      ``extra`` (the action). No token then sees the whole input: only the head can combine them,
      as it combines the per-part PointNets' tokens of a point cloud.

    :param in_dim: flattened observation size
    :param extra_dim: per-sample extra input (the action, for a discriminator)
    :param n_tokens: branches without ``groups``
    :param width: token width
    :param hidden: hidden widths of each branch
    :param groups: disjoint ``[start, stop)`` ranges of the observation, one token each
    """

    def __init__(self, in_dim: int, extra_dim: int = 0, n_tokens: int = 4, width: int = 64, hidden: Sequence[int] = (64,),
                 groups: Optional[Sequence[Sequence[int]]] = None) -> None:
        super().__init__()
        self.groups = check_token_groups(groups, in_dim) if groups is not None else None
        if self.groups is None and n_tokens < 1:
            raise ValueError(f"n_tokens: expected >= 1, got {n_tokens}")
        self.extra_dim = extra_dim
        self.width = width
        if self.groups is None:
            inputs = [in_dim + extra_dim] * n_tokens
        else:
            inputs = [stop - start for start, stop in self.groups] + ([extra_dim] if extra_dim else [])
        self.n_tokens = len(inputs)
        self.branches = nn.ModuleList()
        for w_in in inputs:
            layers: list[nn.Module] = []
            for w in hidden:
                layers += [nn.Linear(w_in, w), nn.ReLU()]
                w_in = w
            layers.append(nn.Linear(w_in, width))
            self.branches.append(nn.Sequential(*layers))

    def forward(self, obs: th.Tensor, extra: Optional[th.Tensor] = None) -> th.Tensor:
        x = th.flatten(obs, start_dim=1).float()
        if self.extra_dim and extra is None:
            raise ValueError(f"this backbone takes a per-sample input of size {self.extra_dim} (the action)")
        if self.groups is None:
            if self.extra_dim:
                x = th.cat([x, extra.float()], dim=1)  # type: ignore[union-attr]
            return th.stack([branch(x) for branch in self.branches], dim=1)
        parts = [x[:, start:stop] for start, stop in self.groups]
        if self.extra_dim:
            parts.append(extra.float())  # type: ignore[union-attr]
        return th.stack([branch(part) for branch, part in zip(self.branches, parts)], dim=1)


class MaxPoolHead(nn.Module):
    """Element-wise max over the tokens."""

    def forward(self, tokens: th.Tensor) -> th.Tensor:
        return tokens.amax(dim=1)


class AttentionPoolHead(nn.Module):
    """A Transformer encoder layer over the tokens, then attention pooling with a learned score.

    :param width: token width
    :param n_heads: attention heads
    :param ff_dim: feed-forward width of the Transformer layer
    """

    def __init__(self, width: int, n_heads: int = 4, ff_dim: Optional[int] = None) -> None:
        super().__init__()
        self.encoder = nn.TransformerEncoderLayer(
            d_model=width, nhead=n_heads, dim_feedforward=ff_dim or 2 * width, dropout=0.0, batch_first=True
        )
        self.score = nn.Linear(width, 1)

    def forward(self, tokens: th.Tensor) -> th.Tensor:
        encoded = self.encoder(tokens)
        weights = th.softmax(self.score(encoded), dim=1)
        return (weights * encoded).sum(dim=1)


class ProgressiveHead(nn.Module):
    """``(1 - alpha) * maxpool + alpha * attention-pool``, with alpha set from outside (a schedule).

    At ``alpha == 0`` the output is exactly the max-pool output and at ``alpha == 1``
    exactly the attention-pool output; the unused branch is then not computed.
    """

    def __init__(self, width: int, n_heads: int = 4, ff_dim: Optional[int] = None) -> None:
        super().__init__()
        self.max_pool = MaxPoolHead()
        self.attention_pool = AttentionPoolHead(width, n_heads, ff_dim)
        # float64 so that a checkpoint restores the scheduled value exactly.
        self.register_buffer("alpha", th.zeros((), dtype=th.float64))

    def set_alpha(self, alpha: float) -> None:
        if not 0.0 <= alpha <= 1.0:
            raise ValueError(f"alpha: expected a value in [0, 1], got {alpha}")
        cast(th.Tensor, self.alpha).fill_(alpha)

    def forward(self, tokens: th.Tensor) -> th.Tensor:
        alpha = float(cast(th.Tensor, self.alpha))
        if alpha == 0.0:
            return self.max_pool(tokens)
        if alpha == 1.0:
            return self.attention_pool(tokens)
        return (1.0 - alpha) * self.max_pool(tokens) + alpha * self.attention_pool(tokens)


def make_head(kind: str, width: int, n_heads: int = 4, ff_dim: Optional[int] = None) -> nn.Module:
    """``"max"``, ``"attention"`` or ``"progressive"``."""
    if kind == "max":
        return MaxPoolHead()
    if kind == "attention":
        return AttentionPoolHead(width, n_heads, ff_dim)
    if kind == "progressive":
        return ProgressiveHead(width, n_heads, ff_dim)
    raise ValueError(f"head: expected one of {HEADS}, got {kind!r}")


class PointCloudExtractor(BaseFeaturesExtractor):
    """SB3 features extractor for the project's point-cloud layout: backbone, then a pooling head.

    :param observation_space: a Dict space with the project's point-cloud keys
    :param width: token width, also the feature size
    :param pointnet_hidden: hidden widths of each PointNet
    :param state_hidden: hidden widths of the robot-state MLP
    :param head: ``"attention"`` (Transformer + attention pooling, the default for policy and critics),
        ``"max"`` or ``"progressive"``
    :param n_heads: attention heads
    :param action_dim: for a critic, the action size: the action then joins every point's input
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        width: int = 192,
        pointnet_hidden: Sequence[int] = (64, 128),
        state_hidden: Sequence[int] = (128,),
        head: str = "attention",
        n_heads: int = 4,
        action_dim: int = 0,
    ) -> None:
        layout = PointCloudLayout.from_space(observation_space)
        super().__init__(observation_space, features_dim=width)
        self.action_dim = action_dim
        self.backbone = PointCloudBackbone(layout, action_dim, width, pointnet_hidden, state_hidden)
        self.head = make_head(head, width, n_heads)

    def forward(self, observations: dict[str, th.Tensor], actions: Optional[th.Tensor] = None) -> th.Tensor:  # type: ignore[override]
        return self.head(self.backbone(observations, actions))
