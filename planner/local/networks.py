"""The actor and critic of SI 3.1 (docs/method.md §4), with an exact fast path for binary images.

Both networks share one trunk design (separate weights):

    image (1, W, W, W) ─ Conv3d(1→32, k2, s1, p1) ─ BatchNorm3d ─ ReLU ─ MaxPool3d(2)
                       ─ Conv3d(32→64, k2, s1, p1) ─ BatchNorm3d ─ ReLU ─ MaxPool3d(2) ─ flatten
    actor:  goal (6)         ─ Linear(→32) ─ ReLU ┐
    critic: goal (6) ⧺ a (2) ─ Linear(→32) ─ ReLU ┴ concat ─ Linear(→64) ─ ReLU ─ Linear
                                                        actor: → 2, tanh   critic: → 1

For W = 11 the trunk gives 64 × 3³ = 1 728 features.

**Fast path.** The sensor image is binary, so conv1 at each output position depends only on
which of its 2³ inputs are set: one of 256 patterns. The first block therefore reduces to a
256 × 32 table — pattern → conv1 output — normalised with batch statistics computed from the
pattern histogram, ReLU'd, and max-pooled by picking, per channel, the best of the 8 patterns
in each pooling window (windows are de-duplicated first: most of a sensor frame is empty).
The second block uses the fact that BatchNorm is a per-channel affine map ``a y + b``: for
``a >= 0`` max-pool and ReLU commute with it, for ``a < 0`` max-pool becomes min-pool, so the
normalisation runs on the pooled 3³ tensor while its statistics still come from the full 7³
output. Both are the same function as the layer stack above, gradients included (tested
against it); parameters and buffers live in ordinary ``Conv3d``/``BatchNorm3d`` modules, so a
state dict is the plain layer stack's.
"""

from __future__ import annotations

import itertools

import torch
import torch.nn.functional as F
from torch import nn

from planner.local.network_config import NetworkConfig  # noqa: F401 (re-exported)


# Every 2×2×2 binary pattern, bit 4·d1 + 2·d2 + d3 for kernel offset (d1, d2, d3), which is
# the order of Conv3d's flattened weight.
_PATTERN_BITS = torch.tensor(
    [[(p >> b) & 1 for b in range(8)] for p in range(256)], dtype=torch.float32
)
_OFFSETS = list(itertools.product((0, 1), repeat=3))


def binary_patterns(images: torch.Tensor, as_index: bool = True) -> torch.Tensor:
    """Pattern index (0–255) of every conv1 output position.

    Parameters
    ----------
    images : Tensor of uint8/bool/float {0, 1}, shape (B, W, W, W)

    Returns
    -------
    Tensor of int64 (uint8 unless ``as_index``), shape (B, W+1, W+1, W+1)
    """
    # uint8 arithmetic: a pattern fits in a byte and the shifts run 8x wider per instruction.
    x = F.pad(images.to(torch.uint8), (1, 1, 1, 1, 1, 1))
    o = x.shape[1] - 1
    pat = torch.zeros((x.shape[0], o, o, o), dtype=torch.uint8, device=x.device)
    for d1, d2, d3 in _OFFSETS:
        pat |= x[:, d1 : d1 + o, d2 : d2 + o, d3 : d3 + o] << (4 * d1 + 2 * d2 + d3)
    return pat.to(torch.int64) if as_index else pat


def _batch_norm_stats(bn: nn.BatchNorm3d, mean, var, count, training: bool):
    """Batch statistics in training (updating the running ones), running ones in eval."""
    if training:
        if not bn.momentum:
            return mean, var
        with torch.no_grad():
            m = bn.momentum
            bn.running_mean.mul_(1 - m).add_(mean.detach(), alpha=m)
            bn.running_var.mul_(1 - m).add_(var.detach() * (count / max(count - 1, 1)), alpha=m)
            bn.num_batches_tracked += 1
        return mean, var
    return bn.running_mean, bn.running_var


class _BatchNormReluPool(torch.autograd.Function):
    """MaxPool3d(2)(ReLU(BatchNorm3d(y))) computed on the pooled tensor, with a one-pass backward.

    BatchNorm is ``z = a y + b`` per channel (``a = γ/σ``). ReLU and max-pool commute with it
    for ``a >= 0``; for ``a < 0`` the max of z sits at the min of y. So pooling picks, per
    channel, the argmax or argmin of y, and only the 3³ picked values are normalised. The
    backward is BatchNorm's: a sparse term at the picked positions plus a dense term that is
    affine in y per channel (from the batch mean and variance), ``A_c + B_c y``.
    """

    @staticmethod
    def forward(ctx, y, weight, bias, running_mean, running_var, bn, training):
        batch, chans = y.shape[:2]
        n = y.numel() // chans
        flat = y.detach().permute(0, 2, 3, 4, 1).reshape(-1, chans)  # a view when channels-last
        if training:
            mean = flat.mean(dim=0)
            var = (flat * flat).mean(dim=0).sub_(mean * mean).clamp_(min=0.0)
            _batch_norm_stats(bn, mean, var, float(n), True)
        else:
            mean, var = running_mean, running_var
        inv_std = torch.rsqrt(var + bn.eps)
        scale = weight * inv_std
        top, idx = F.max_pool3d(y, 2, return_indices=True)
        negative = torch.nonzero(scale < 0).flatten()
        if negative.numel():
            low, low_idx = F.max_pool3d(-y.index_select(1, negative), 2, return_indices=True)
            top = top.index_copy(1, negative, -low)
            idx = idx.index_copy(1, negative, low_idx)
        xhat = (top - mean.view(1, -1, 1, 1, 1)) * inv_std.view(1, -1, 1, 1, 1)
        out = F.relu(xhat * weight.view(1, -1, 1, 1, 1) + bias.view(1, -1, 1, 1, 1))
        ctx.save_for_backward(y, weight, mean, inv_std, xhat, out, idx)
        ctx.training = training
        ctx.n = n
        return out

    @staticmethod
    def backward(ctx, grad_out):
        y, weight, mean, inv_std, xhat, out, idx = ctx.saved_tensors
        batch, chans = y.shape[:2]
        g = grad_out * (out > 0)  # dL/dz at the picked positions
        grad_bias = g.sum(dim=(0, 2, 3, 4))
        grad_weight = (g * xhat).sum(dim=(0, 2, 3, 4))
        scale = weight * inv_std
        if ctx.training:
            # dL/dy = a (G - dβ/N - x̂ dγ/N): the dense part is A + B y per channel.
            coef_b = -scale * inv_std * grad_weight / ctx.n
            coef_a = -scale * (grad_bias - mean * inv_std * grad_weight) / ctx.n
            grad_y = torch.addcmul(coef_a.view(1, -1, 1, 1, 1), coef_b.view(1, -1, 1, 1, 1), y)
        else:
            grad_y = torch.zeros_like(y)
        grad_y = grad_y.contiguous(memory_format=torch.channels_last_3d)
        # Scatter the sparse part into channels-last storage: offset (b·DHW + s)·C + c.
        spatial = y.shape[2] * y.shape[3] * y.shape[4]
        b_idx = torch.arange(batch, device=y.device).view(-1, 1, 1, 1, 1)
        c_idx = torch.arange(chans, device=y.device).view(1, -1, 1, 1, 1)
        offset = ((b_idx * spatial + idx) * chans + c_idx).flatten()
        storage = grad_y.permute(0, 2, 3, 4, 1).reshape(-1)
        storage.index_add_(0, offset, (g * scale.view(1, -1, 1, 1, 1)).flatten())
        return grad_y, grad_weight, grad_bias, None, None, None, None


class Trunk(nn.Module):
    """Two Conv3d–BatchNorm–ReLU–MaxPool blocks (SI 3.1)."""

    def __init__(self, cfg: NetworkConfig):
        super().__init__()
        self.cfg = cfg
        self.conv1 = nn.Conv3d(1, cfg.conv1_filters, 2, 1, 1)
        self.bn1 = nn.BatchNorm3d(cfg.conv1_filters)
        self.conv2 = nn.Conv3d(cfg.conv1_filters, cfg.conv2_filters, 2, 1, 1)
        self.bn2 = nn.BatchNorm3d(cfg.conv2_filters)

    # -- reference path: the plain layer stack, for any input --------------------------------

    def forward_reference(self, images: torch.Tensor) -> torch.Tensor:
        x = images.to(torch.float32).unsqueeze(1)
        x = F.max_pool3d(F.relu(self.bn1(self.conv1(x))), 2)
        x = F.max_pool3d(F.relu(self.bn2(self.conv2(x))), 2)
        return x.flatten(1)

    # -- fast path: binary images only --------------------------------------------------------

    def _block1(self, images: torch.Tensor) -> torch.Tensor:
        """Conv1–BN–ReLU–MaxPool through the pattern table; returns (B, 32, P, P, P)."""
        batch = images.shape[0]
        pat8 = binary_patterns(images, as_index=False)
        pat = pat8.to(torch.int64)
        o = pat.shape[1]
        p = o // 2
        c1 = self.conv1.out_channels
        bits = _PATTERN_BITS.to(images.device)
        table = bits @ self.conv1.weight.view(c1, 8).t() + self.conv1.bias  # (256, C)
        counts = torch.bincount(pat.flatten(), minlength=256).to(torch.float32)
        n = float(pat.numel())
        mean = counts @ table / n
        var = counts @ (table - mean) ** 2 / n
        mean, var = _batch_norm_stats(self.bn1, mean, var, n, self.training)
        table = F.relu(
            (table - mean) * torch.rsqrt(var + self.bn1.eps) * self.bn1.weight + self.bn1.bias
        )
        # Pooling windows: 8 patterns each; the 8 bytes read as one int64 are a unique key.
        win = pat8[:, : 2 * p, : 2 * p, : 2 * p].reshape(batch, p, 2, p, 2, p, 2)
        win = win.permute(0, 1, 3, 5, 2, 4, 6).reshape(-1, 8).contiguous()
        keys = win.view(torch.int64).view(-1)
        uniq, inverse = torch.unique(keys, return_inverse=True)
        uwin = uniq.view(torch.uint8).view(-1, 8).to(torch.int64)  # (U, 8) back to patterns
        values = table.index_select(0, uwin.flatten()).view(-1, 8, c1)  # (U, 8, C)
        pooled = values.amax(dim=1).index_select(0, inverse)  # (B·P³, C)
        return pooled.view(batch, p, p, p, c1).permute(0, 4, 1, 2, 3)

    def _block2(self, x: torch.Tensor) -> torch.Tensor:
        """Conv2–BN–ReLU–MaxPool with the normalisation moved after the pooling."""
        y = self.conv2(x)
        bn = self.bn2
        return _BatchNormReluPool.apply(
            y, bn.weight, bn.bias, bn.running_mean, bn.running_var, bn, self.training
        )

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """Trunk features (B, F) of binary images (B, W, W, W)."""
        x = self._block1(images).contiguous(memory_format=torch.channels_last_3d)
        return self._block2(x).reshape(images.shape[0], -1)


class Actor(nn.Module):
    """μ(image, goal) → (w1, w2) ∈ [-1, 1]²."""

    def __init__(self, cfg: NetworkConfig = NetworkConfig()):
        super().__init__()
        self.cfg = cfg
        self.trunk = Trunk(cfg)
        self.goal = nn.Linear(6, cfg.goal_units)
        self.merge = nn.Linear(cfg.trunk_features() + cfg.goal_units, cfg.merge_units)
        self.out = nn.Linear(cfg.merge_units, 2)

    def preactivation(self, features: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """The two outputs before the tanh."""
        h = torch.cat([features, F.relu(self.goal(goal))], dim=1)
        return self.out(F.relu(self.merge(h)))

    def head(self, features: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.preactivation(features, goal))

    def forward(self, images: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return self.head(self.trunk(images), goal)


class Critic(nn.Module):
    """Q(image, goal, action) → scalar."""

    def __init__(self, cfg: NetworkConfig = NetworkConfig()):
        super().__init__()
        self.cfg = cfg
        self.trunk = Trunk(cfg)
        self.goal = nn.Linear(8, cfg.goal_units)
        self.merge = nn.Linear(cfg.trunk_features() + cfg.goal_units, cfg.merge_units)
        self.out = nn.Linear(cfg.merge_units, 1)

    def head(self, features: torch.Tensor, goal: torch.Tensor, action: torch.Tensor):
        h = torch.cat([features, F.relu(self.goal(torch.cat([goal, action], dim=1)))], dim=1)
        return self.out(F.relu(self.merge(h))).squeeze(1)

    def forward(self, images: torch.Tensor, goal: torch.Tensor, action: torch.Tensor):
        return self.head(self.trunk(images), goal, action)


def parameter_count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
